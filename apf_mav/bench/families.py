"""The scenario families of the benchmark suite, one builder each.

A builder takes the scenario's random generator and the robot's start and returns the goal
and the obstacles (scenario-file dicts). :data:`FAMILIES` is the suite's cycle: scenario
``k`` belongs to ``FAMILIES[k % len(FAMILIES)]``, so every prefix of a suite (the quick
one) covers the families evenly. Whether the safety filter's assumptions hold is not
decided here but measured on the result (:mod:`apf_mav.bench.assumptions`); some families
break them on purpose (``fast_crosser``: faster than the robot; ``patrol``: instant
reversals).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.bench.assumptions import FILTER_ASSUMPTIONS
from apf_mav.bench.worlds import (
    DURATION_S,
    ROBOT_RADIUS_M,
    aimed_obstacles,
    bound_radius,
    circle_goal,
    clear_of,
    constant_acceleration_goal,
    course,
    goal_at,
    lst,
    moving,
    obstacle,
    perp,
    random_shape,
    rectangle,
    slow_goal,
    sphere,
    static,
    unit,
    waypoint_goal,
)

Goal = dict[str, Any]
Obstacles = list[dict[str, Any]]
Builder = Callable[[np.random.Generator, np.ndarray], tuple[Goal, Obstacles]]


@dataclass(frozen=True, slots=True)
class Family:
    """A family: its name, a line for the docs, its share of 3-D scenarios, its builder."""

    name: str
    title: str
    share_3d: float
    build: Builder


def _start(rng: np.random.Generator, robot: np.ndarray, lo: float = 8.0,
           hi: float = 16.0) -> np.ndarray:
    return robot + unit(rng, robot.size) * rng.uniform(lo, hi)


def _heading(rng: np.random.Generator, robot: np.ndarray) -> np.ndarray:
    return unit(rng, robot.size, vertical_scale=0.0)


def _with_aimed(goal: Goal, rng: np.random.Generator, robot: np.ndarray, lo: int,
                hi: int) -> tuple[Goal, Obstacles]:
    return goal, aimed_obstacles(rng, robot, goal, int(rng.integers(lo, hi + 1)))


# ------------------------------------------------------- moving goals, aimed obstacles


def circle(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    return _with_aimed(circle_goal(rng, _start(rng, robot)), rng, robot, 1, 10)


def waypoints(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    return _with_aimed(waypoint_goal(rng, _start(rng, robot)), rng, robot, 1, 10)


def constant_acceleration(rng: np.random.Generator,
                          robot: np.ndarray) -> tuple[Goal, Obstacles]:
    return _with_aimed(constant_acceleration_goal(rng, _start(rng, robot)), rng, robot, 1, 10)


def weave(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """The goal drifts along a line and weaves across it: lateral acceleration +-A
    (0.3-1.2 m/s^2) switched every 1.5-3 s, a lateral speed swinging between +-A T / 2."""
    u = _heading(rng, robot)
    side = perp(u)
    start = _start(rng, robot)
    base = u * rng.uniform(0.4, 1.2)
    a_lat = rng.uniform(0.3, 1.2)
    half = rng.uniform(1.5, 3.0)
    segments, t, sign = [], 0.0, 1.0
    while t < DURATION_S:
        segments.append({"duration_s": round(half, 4), "acceleration": lst(side * a_lat * sign)})
        t += half
        sign = -sign
    goal = {"motion": "piecewise_acceleration", "position": lst(start),
            "velocity": lst(base - side * a_lat * half / 2.0), "segments": segments}
    return _with_aimed(goal, rng, robot, 1, 3)


def accel_brake(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """From rest: accelerate 0.4-1.2 m/s^2 for 2-4 s, cruise 2-6 s, brake 0.5-1.5 m/s^2
    to a stop, hold."""
    u = unit(rng, robot.size, 0.2)
    a_up, t_up = rng.uniform(0.4, 1.2), rng.uniform(2.0, 4.0)
    a_dn = rng.uniform(0.5, 1.5)
    v_top = a_up * t_up
    goal = {"motion": "piecewise_acceleration", "position": lst(_start(rng, robot, 6.0, 12.0)),
            "segments": [{"duration_s": round(t_up, 4), "acceleration": lst(u * a_up)},
                         {"duration_s": round(rng.uniform(2.0, 6.0), 4),
                          "acceleration": lst(0.0 * u)},
                         {"duration_s": round(v_top / a_dn, 4), "acceleration": lst(-u * a_dn)}]}
    return _with_aimed(goal, rng, robot, 1, 3)


def local_minimum(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """Fig. 5: robot, obstacle and goal on one line, the obstacle between, moving together."""
    line = _heading(rng, robot)
    gap = rng.uniform(8.0, 14.0)
    speed = rng.uniform(0.3, 1.0)
    goal = moving(robot + line * gap, line * speed, 0.0 * line)
    obs0 = robot + line * gap * rng.uniform(0.4, 0.6)
    return goal, [obstacle(1, moving(obs0, line * speed, 0.0 * line),
                           sphere(rng.uniform(0.8, 1.5)), "local_minimum")]


# ------------------------------------------------------------------------- static worlds


def static_block(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """1-4 obstacles that do not move, on the straight path to a still or slow goal."""
    g0 = _start(rng, robot, 12.0, 18.0)
    goal = slow_goal(rng, g0, 0.3)
    out: Obstacles = []
    for _ in range(12):
        if len(out) >= int(rng.integers(1, 5)):
            break
        centre = robot + (g0 - robot) * rng.uniform(0.3, 0.75) + unit(rng, robot.size) * \
            rng.uniform(0.0, 0.5)
        obs = obstacle(len(out) + 1, static(centre),
                       random_shape(rng, robot.size, 0.5, 1.5, 0.5), "static")
        if clear_of(obs, [robot], ROBOT_RADIUS_M + 1.5) and clear_of(obs, [g0], 1.5):
            out.append(obs)
    return goal, out


def wall(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """A long wall (6-14 m, 0.3-1 m thick) across the path, the goal 4-8 m behind it."""
    u = _heading(rng, robot)
    dist = rng.uniform(5.0, 9.0)
    half_len = rng.uniform(3.0, 7.0)
    centre = robot + u * dist + perp(u) * rng.uniform(-0.6, 0.6) * half_len
    shape = rectangle(perp(u), half_len, rng.uniform(0.15, 0.5))
    goal = slow_goal(rng, robot + u * (dist + rng.uniform(4.0, 8.0)), 0.2, 0.7)
    return goal, [obstacle(1, static(centre), shape, "wall")]


def cup(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """A non-convex cup of three convex walls, open towards the robot, the goal behind its
    bottom: the straight line leads in."""
    u = _heading(rng, robot)
    side = perp(u)
    bottom = rng.uniform(7.0, 10.0)
    depth = rng.uniform(2.5, min(4.5, bottom - 3.0))
    half_w = rng.uniform(1.5, 2.5)
    th = rng.uniform(0.2, 0.3)
    tilt = rng.uniform(-0.8, 0.8)
    base = robot + u * bottom + side * tilt
    parts = [(base, rectangle(side, half_w + th, th)),
             (base + side * (half_w + th) - u * depth / 2.0, rectangle(u, depth / 2.0 + th, th)),
             (base - side * (half_w + th) - u * depth / 2.0, rectangle(u, depth / 2.0 + th, th))]
    goal = slow_goal(rng, robot + u * (bottom + rng.uniform(3.0, 6.0)), 0.2, 0.7)
    return goal, [obstacle(k + 1, static(c), s, "cup") for k, (c, s) in enumerate(parts)]


def goal_behind(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """Goal non-reachable with obstacles nearby (GNRON): the goal sits 1.3-2.5 m behind an
    obstacle's surface on the robot's line of approach; both still, or drifting together."""
    ndim = robot.size
    u = _heading(rng, robot)
    shape = random_shape(rng, ndim, 0.8, 1.5, 0.4)
    r = bound_radius(shape)
    centre = robot + u * rng.uniform(6.0, 10.0)
    g0 = centre + u * (r + rng.uniform(1.3, 2.5)) + perp(u) * rng.uniform(-0.3, 0.3)
    drift = u * rng.uniform(0.1, 0.4) if rng.random() < 0.3 else 0.0 * u
    return moving(g0, drift), [obstacle(1, moving(centre, drift), shape, "goal_behind")]


# ------------------------------------------------------------------- crowds, adversaries


def crowd(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """8-20 slow obstacles (0.2-1 m/s) in a corridor 4-7 m wide between two walls."""
    u = _heading(rng, robot)
    side = perp(u)
    length = rng.uniform(16.0, 22.0)
    width = rng.uniform(4.0, 7.0)
    g0 = robot + u * length
    goal = slow_goal(rng, g0, 0.3, 0.6)
    mid = robot + u * (length / 2.0 + 1.0)
    walls = [obstacle(k + 1, static(mid + side * s * (width / 2.0 + 0.25)),
                      rectangle(u, length / 2.0 + 4.0, 0.25), "corridor_wall")
             for k, s in enumerate((1.0, -1.0))]
    people: Obstacles = []
    want = int(rng.integers(8, 21))
    for _ in range(10 * want):
        if len(people) >= want:
            break
        r = rng.uniform(0.25, 0.5)
        p0 = robot + u * rng.uniform(3.0, length + 2.0) + side * rng.uniform(
            -(width / 2.0 - r - 0.2), width / 2.0 - r - 0.2)
        number = len(walls) + len(people) + 1
        if rng.random() < 0.7:
            motion = moving(p0, u * rng.uniform(0.3, 1.0) * (1.0 if rng.random() < 0.5 else -1.0))
        else:
            rad = rng.uniform(0.5, 1.0)
            motion = {"motion": "circle", "center": lst(p0), "radius_m": round(rad, 3),
                      "angular_rate_rad_s": round(rng.uniform(0.2, 0.5) / rad, 4),
                      "phase_rad": round(rng.uniform(0.0, 2.0 * math.pi), 4)}
        person = obstacle(number, motion, sphere(r), "walker")
        start = np.asarray(motion.get("position", motion.get("center")), float)
        if float(np.linalg.norm(start - robot)) > r + ROBOT_RADIUS_M + 2.5 and \
                float(np.linalg.norm(start - g0)) > r + 1.0:
            people.append(person)
    return goal, walls + people


def chaser(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """1-3 adversaries accelerating at the robot, |a| <= A_o, slower than the robot, for
    6-12 s (then they brake to rest: a capture is possible afterwards)."""
    ndim = robot.size
    g0 = _start(rng, robot, 10.0, 16.0)
    goal = slow_goal(rng, g0, 0.4)
    a_o = FILTER_ASSUMPTIONS.obstacle_accel_bound_m_s2
    out: Obstacles = []
    for _ in range(30):
        if len(out) >= int(rng.integers(1, 4)):
            break
        p0 = robot + unit(rng, ndim) * rng.uniform(6.0, 14.0)
        v0 = unit(rng, ndim) * rng.uniform(0.0, 1.0)
        motion = {"motion": "chaser", "position": lst(p0), "velocity": lst(v0),
                  "max_speed_m_s": round(rng.uniform(1.5, 3.0), 3),
                  "max_accel_m_s2": round(a_o * rng.uniform(0.6, 1.0), 4),
                  "chase_s": round(rng.uniform(6.0, 12.0), 2)}
        obs = obstacle(len(out) + 1, motion, sphere(rng.uniform(0.3, 1.0)), "chaser")
        if clear_of(obs, [robot], ROBOT_RADIUS_M + 4.0) and clear_of(obs, [g0], 1.0):
            out.append(obs)
    return goal, out


def fast_crosser(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """One obstacle crossing the path at 5-7 m/s (faster than the robot can fly), plus 0-2
    slow aimed ones."""
    ndim = robot.size
    g0 = _start(rng, robot, 10.0, 16.0)
    goal = slow_goal(rng, g0, 0.5)
    heading = (g0 - robot) / float(np.linalg.norm(g0 - robot))
    t_c = rng.uniform(2.0, 5.0)
    p_c = robot + heading * min(0.5 * 4.0 * t_c, 0.8 * float(np.linalg.norm(g0 - robot))) \
        + unit(rng, ndim) * rng.uniform(0.0, 0.6)
    vel = course(rng, "crossing", heading) * rng.uniform(5.0, 7.0)
    fast = obstacle(1, moving(p_c - vel * t_c, vel), sphere(rng.uniform(0.4, 1.0)),
                    "fast_crosser", aim_t_s=round(float(t_c), 4), aim_point=lst(p_c))
    slow = aimed_obstacles(rng, robot, goal, int(rng.integers(0, 3)), first=2,
                           speed=(0.3, 1.5))
    return goal, [fast, *slow]


def patrol(rng: np.random.Generator, robot: np.ndarray) -> tuple[Goal, Obstacles]:
    """2-5 obstacles patrolling back and forth across the path (waypoints): they reverse
    instantly at each end, an unbounded acceleration the filter does not assume."""
    ndim = robot.size
    g0 = _start(rng, robot, 10.0, 16.0)
    goal = slow_goal(rng, g0, 0.4)
    heading = (g0 - robot) / float(np.linalg.norm(g0 - robot))
    out: Obstacles = []
    for _ in range(30):
        if len(out) >= int(rng.integers(2, 6)):
            break
        mid = robot + (g0 - robot) * rng.uniform(0.25, 0.8)
        across = course(rng, "crossing", heading)
        half = rng.uniform(2.0, 5.0)
        a, b = mid - across * half, mid + across * half
        motion = {"motion": "waypoints", "waypoints": [lst(a), lst(b)],
                  "speed_m_s": round(rng.uniform(0.8, 2.0), 3), "loop": True}
        obs = obstacle(len(out) + 1, motion, random_shape(rng, ndim, 0.3, 0.9), "patrol")
        if min(float(np.linalg.norm(p - robot)) for p in (a, b)) > 3.5 and \
                float(np.linalg.norm(mid - g0)) > 2.0:
            out.append(obs)
    return goal, out


FAMILIES: tuple[Family, ...] = (
    Family("circle", "circle goal, 1-10 aimed obstacles", 0.35, circle),
    Family("static_block", "still obstacles on the path", 0.35, static_block),
    Family("wall", "a long wall across the path", 0.0, wall),
    Family("chaser", "1-3 chasers for 6-12 s, |a| <= A_o", 0.35, chaser),
    Family("waypoints", "waypoint goal, 1-10 aimed obstacles", 0.35, waypoints),
    Family("cup", "non-convex cup of 3 walls", 0.0, cup),
    Family("crowd", "8-20 slow obstacles in a corridor", 0.0, crowd),
    Family("weave", "weaving goal, 1-3 aimed obstacles", 0.35, weave),
    Family("goal_behind", "goal close behind an obstacle (GNRON)", 0.35, goal_behind),
    Family("constant_acceleration", "the paper's goal, 1-10 aimed obstacles", 0.35,
           constant_acceleration),
    Family("fast_crosser", "one crosser faster than the robot", 0.35, fast_crosser),
    Family("accel_brake", "goal accelerates then brakes, 1-3 aimed", 0.35, accel_brake),
    Family("patrol", "back-and-forth patrols (instant reversals)", 0.35, patrol),
    Family("local_minimum", "Fig. 5 local minimum", 0.35, local_minimum),
)

FAMILY_NAMES = tuple(f.name for f in FAMILIES)

__all__ = ["FAMILIES", "FAMILY_NAMES", "Family", "goal_at"]
