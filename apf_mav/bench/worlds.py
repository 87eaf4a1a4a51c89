"""Building blocks of the generated scenarios: the shared settings, goals, obstacles.

Everything is a plain dict in the scenario file layout (``apf_mav.scenario``); keys that
start with ``_`` are the generator's private tags (dropped by ``strip_private``).
Local NED metres, seconds; the robot starts at rest at the origin (10 m up in 3-D).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Robot and capture settings shared by every generated scenario.
ROBOT_RADIUS_M = 0.5
CAPTURE_RADIUS_M = 0.5
CAPTURE_SPEED_M_S = 0.5
MAX_SPEED_M_S = 4.0
MAX_ACCEL_M_S2 = 4.0
DT_S = 0.1
DURATION_S = 25.0

KINDS = ("crossing", "head_on", "random")
#: Aimed obstacles never get faster than this over a run (below the robot's 4 m/s).
AIMED_TOP_SPEED_M_S = 3.6


def unit(rng: np.random.Generator, ndim: int, vertical_scale: float = 0.3) -> np.ndarray:
    """A random direction; in 3-D its vertical part scaled by ``vertical_scale``."""
    u = rng.normal(size=ndim)
    if ndim == 3:
        u[2] *= vertical_scale
    return u / max(float(np.linalg.norm(u)), 1e-9)


def perp(u: np.ndarray) -> np.ndarray:
    """A horizontal unit vector perpendicular to ``u`` (rotated +90 degrees in x-y)."""
    out = np.zeros_like(u)
    out[0], out[1] = -u[1], u[0]
    return out / max(float(np.linalg.norm(out)), 1e-9)


def lst(v: np.ndarray) -> list[float]:
    return [round(float(x), 4) for x in v]


def robot_start(ndim: int) -> np.ndarray:
    robot = np.zeros(ndim)
    if ndim == 3:
        robot[2] = -10.0  # 10 m up (NED z is down)
    return robot


def static(position: np.ndarray) -> dict[str, Any]:
    return {"motion": "constant_acceleration", "position": lst(position)}


def moving(position: np.ndarray, velocity: np.ndarray,
           acceleration: np.ndarray | None = None) -> dict[str, Any]:
    out = {"motion": "constant_acceleration", "position": lst(position),
           "velocity": lst(velocity)}
    if acceleration is not None:
        out["acceleration"] = lst(acceleration)
    return out


def sphere(radius: float) -> dict[str, Any]:
    return {"type": "sphere", "radius": round(float(radius), 4)}


def regular_polygon(rng: np.random.Generator, radius: float) -> dict[str, Any]:
    n = int(rng.integers(3, 7))
    angles = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False) + rng.uniform(0.0, 1.0)
    return {"type": "polygon", "vertices": [[round(radius * math.cos(a), 4),
                                             round(radius * math.sin(a), 4)] for a in angles]}


def rectangle(along: np.ndarray, half_length: float, half_width: float) -> dict[str, Any]:
    """A rectangle centred on the obstacle's position, its long side along ``along``."""
    a = np.asarray(along[:2], float) / max(float(np.linalg.norm(along[:2])), 1e-9)
    b = np.array([-a[1], a[0]])
    corners = [a * sa * half_length + b * sb * half_width
               for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return {"type": "polygon", "vertices": [lst(c) for c in corners]}


def random_shape(rng: np.random.Generator, ndim: int, lo: float = 0.3,
                 hi: float = 1.5, polygon_share: float = 0.3) -> dict[str, Any]:
    radius = float(rng.uniform(lo, hi))
    if ndim == 2 and rng.random() < polygon_share:
        return regular_polygon(rng, radius)
    return sphere(radius)


def bound_radius(shape: dict[str, Any]) -> float:
    if shape["type"] == "sphere":
        return float(shape["radius"])
    return max(math.hypot(x, y) for x, y in shape["vertices"])


def obstacle(number: int, motion: dict[str, Any], shape: dict[str, Any],
             kind: str, **tags: Any) -> dict[str, Any]:
    out = {"id": f"obs{number}", **motion, "shape": shape, "_kind": kind}
    out.update({f"_{k}": v for k, v in tags.items()})
    return out


def clear_of(obs: dict[str, Any], points: list[np.ndarray], margin: float) -> bool:
    """The obstacle's start is more than its bounding radius + ``margin`` from each point."""
    q0 = np.asarray(obs["position"], float)
    r = bound_radius(obs["shape"])
    return all(float(np.linalg.norm(q0 - p)) > r + margin for p in points)


# ---------------------------------------------------------------------------- goals


def goal_at(goal: dict[str, Any], ndim: int, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The goal's position and velocity at ``t`` (through the scenario's own motions)."""
    from apf_mav.scenario import Scenario

    scen = Scenario.from_dict({
        "name": "probe", "ndim": ndim, "duration_s": 1.0, "dt_s": 0.1,
        "robot": {"position": [0.0] * ndim}, "goal": goal})
    k = scen.goal.at(t)
    return k.pos, k.vel


def circle_goal(rng: np.random.Generator, start: np.ndarray) -> dict[str, Any]:
    """Speed r w in [0.8, 2.0] m/s on a 4-10 m radius: the acceleration vector turns."""
    radius = rng.uniform(4.0, 10.0)
    speed = rng.uniform(0.8, 2.0)
    rate = speed / radius * (1.0 if rng.random() < 0.5 else -1.0)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    center = start.copy()
    center[0] -= radius * math.cos(phase)
    center[1] -= radius * math.sin(phase)
    return {"motion": "circle", "center": lst(center), "radius_m": round(radius, 3),
            "angular_rate_rad_s": round(rate, 5), "phase_rad": round(phase, 5)}


def waypoint_goal(rng: np.random.Generator, start: np.ndarray) -> dict[str, Any]:
    """3-5 legs of 4-10 m at 0.6-1.8 m/s, half of them looping (velocity steps)."""
    ndim = start.size
    pts = [start]
    for _ in range(int(rng.integers(3, 6)) - 1):
        pts.append(pts[-1] + unit(rng, ndim) * rng.uniform(4.0, 10.0))
    return {"motion": "waypoints", "waypoints": [lst(p) for p in pts],
            "speed_m_s": round(float(rng.uniform(0.6, 1.8)), 3),
            "loop": bool(rng.random() < 0.5)}


def constant_acceleration_goal(rng: np.random.Generator, start: np.ndarray) -> dict[str, Any]:
    """The paper's kind: a constant acceleration that turns the start velocity around."""
    ndim = start.size
    v0 = unit(rng, ndim) * rng.uniform(0.5, 1.2)
    acc = -v0 / DURATION_S * rng.uniform(0.8, 2.0) + unit(rng, ndim) * rng.uniform(0.0, 0.06)
    return moving(start, v0, acc)


def slow_goal(rng: np.random.Generator, start: np.ndarray, top_speed: float = 0.4,
              still_share: float = 0.5) -> dict[str, Any]:
    """At rest (``still_share`` of the time) or drifting at up to ``top_speed``."""
    if rng.random() < still_share:
        return static(start)
    return moving(start, unit(rng, start.size, 0.0) * rng.uniform(0.1, top_speed))


# ------------------------------------------------------------------------ obstacles


def aimed_obstacles(rng: np.random.Generator, robot: np.ndarray, goal: dict[str, Any],
                    n_obs: int, first: int = 1, speed: tuple[float, float] = (0.5, 3.0),
                    polygon_share: float = 0.3) -> list[dict[str, Any]]:
    """``n_obs`` obstacles aimed at the robot's predicted path.

    A point ``p_c`` the robot is expected to pass at ``t_c`` (between its start and the
    goal's position then, plus up to 0.8 m for near misses) is reached by the obstacle at
    ``t_c`` on a crossing (60-120 degrees), head-on or random course.
    """
    ndim = robot.size
    g0, _ = goal_at(goal, ndim, 0.0)
    out: list[dict[str, Any]] = []
    attempts = 0
    while len(out) < n_obs and attempts < 20 * max(n_obs, 1):
        attempts += 1
        t_c = rng.uniform(1.5, 0.5 * DURATION_S)
        g_pos, g_vel = goal_at(goal, ndim, t_c)
        reach = min(1.0, t_c * 0.5 * MAX_SPEED_M_S / max(float(np.linalg.norm(g0 - robot)), 1.0))
        p_c = robot + reach * (g_pos - robot)
        heading = g_pos - robot if reach < 1.0 else g_vel
        if float(np.linalg.norm(heading)) < 1e-6:
            heading = unit(rng, ndim)
        heading = heading / float(np.linalg.norm(heading))
        p_c = p_c + unit(rng, ndim) * rng.uniform(0.0, 0.8)
        kind = KINDS[int(rng.choice(3, p=[0.45, 0.3, 0.25]))]
        v0 = rng.uniform(*speed)
        vel = course(rng, kind, heading) * v0
        # a small constant acceleration that keeps it below AIMED_TOP_SPEED over the run
        acc = unit(rng, ndim) * rng.uniform(0.0, min(0.2, max(AIMED_TOP_SPEED_M_S - v0, 0.0)
                                                    / DURATION_S))
        q0 = p_c - vel * t_c - 0.5 * acc * t_c * t_c    # q(t_c) = p_c
        obs = obstacle(first + len(out), moving(q0, vel, acc),
                       random_shape(rng, ndim, polygon_share=polygon_share), kind,
                       aim_t_s=round(float(t_c), 4), aim_point=lst(p_c))
        if clear_of(obs, [robot], ROBOT_RADIUS_M + 2.0) and clear_of(obs, [g0], 1.0):
            out.append(obs)
    return out


def course(rng: np.random.Generator, kind: str, heading: np.ndarray) -> np.ndarray:
    """An obstacle's direction for a ``kind`` of encounter with a robot along ``heading``."""
    ndim = heading.size
    if kind == "head_on":
        d = -heading + unit(rng, ndim) * 0.15
    elif kind == "crossing":
        side = unit(rng, ndim)
        side = side - float(side @ heading) * heading
        side = side / max(float(np.linalg.norm(side)), 1e-9)
        ang = rng.uniform(math.radians(60.0), math.radians(120.0))
        d = math.cos(ang) * heading + math.sin(ang) * side
    else:
        d = unit(rng, ndim)
    return d / max(float(np.linalg.norm(d)), 1e-9)
