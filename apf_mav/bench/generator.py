"""Seeded generator of randomised dynamic scenarios for the quality benchmark.

Every scenario is a plain dict in the scenario file layout (see ``apf_mav.scenario``), so
``Scenario.from_dict`` validates it exactly as it validates a TOML file. Scenario ``k`` of a
suite with seed ``s`` is drawn from ``numpy.random.default_rng([s, k])`` alone: the quick
suite (the first N) is a prefix of the full one, and every planner runs the very same
worlds.

What a scenario holds (local NED metres, seconds):

- a goal whose acceleration changes: a circle (the acceleration vector turns), waypoint
  legs (velocity steps at the corners), or the paper's constant acceleration with a
  turning start velocity, in 2-D or 3-D;
- 1 to 10 moving obstacles, most of them *aimed at the robot's predicted path*: a point
  ``p_c`` the robot is expected to pass at time ``t_c`` (between its start and the goal's
  position then) is chosen, and the obstacle is started so that it reaches ``p_c`` at
  ``t_c``, on a crossing course (60-120 degrees to the robot's heading there), head-on, or
  from a random direction;
- in about one scenario in eight, the paper's local-minimum configuration (Fig. 5):
  robot, obstacle and goal on one line, the obstacle between, obstacle and goal moving
  together along that line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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


@dataclass(frozen=True, slots=True)
class SuiteSpec:
    """Which scenarios to generate: ``count`` scenarios from ``seed``."""

    seed: int
    count: int


def generate_suite(spec: SuiteSpec) -> list[dict[str, Any]]:
    """The ``spec.count`` scenario dicts of the suite ``spec.seed`` (index order)."""
    return [generate_scenario(spec.seed, k) for k in range(spec.count)]


def generate_scenario(seed: int, index: int) -> dict[str, Any]:
    """Scenario ``index`` of suite ``seed``: a dict for ``Scenario.from_dict``.

    The planner table holds only ``model = "yin2009"``; the benchmark replaces it with
    each planner's own table before running.
    """
    rng = np.random.default_rng([seed, index])
    ndim = 3 if rng.random() < 0.35 else 2
    local_min = rng.random() < 0.125
    robot = np.zeros(ndim)
    if ndim == 3:
        robot[2] = -10.0  # 10 m up (NED z is down)
    if local_min:
        goal, obstacles = _local_minimum(rng, robot)
        family = "local_minimum"
    else:
        goal = _goal_motion(rng, robot)
        n_obs = int(rng.integers(1, 11))
        obstacles = _aimed_obstacles(rng, robot, goal, n_obs)
        family = goal["motion"]
    return {
        "name": f"bench_s{seed}_{index:04d}",
        "description": f"generated: {family}, {ndim}-D, {len(obstacles)} obstacle(s)",
        "ndim": ndim,
        "duration_s": DURATION_S,
        "dt_s": DT_S,
        "capture_radius_m": CAPTURE_RADIUS_M,
        "capture_speed_m_s": CAPTURE_SPEED_M_S,
        "robot": {"position": _l(robot), "velocity": _l(np.zeros(ndim)),
                  "radius_m": ROBOT_RADIUS_M},
        "planner": {"model": "yin2009"},
        "goal": goal,
        "obstacles": obstacles,
    }


def scenario_family(scenario: dict[str, Any]) -> str:
    """The family word of a generated scenario (``circle``, ``local_minimum``, ...)."""
    return str(scenario["description"]).split(":", 1)[1].split(",", 1)[0].strip()


# ---------------------------------------------------------------------------- goals

def _unit(rng: np.random.Generator, ndim: int, vertical_scale: float = 0.3) -> np.ndarray:
    u = rng.normal(size=ndim)
    if ndim == 3:
        u[2] *= vertical_scale
    return u / max(float(np.linalg.norm(u)), 1e-9)


def _goal_motion(rng: np.random.Generator, robot: np.ndarray) -> dict[str, Any]:
    ndim = robot.size
    start = robot + _unit(rng, ndim) * rng.uniform(8.0, 16.0)
    choice = rng.random()
    if choice < 0.45:
        # circle: speed r*w in [0.8, 2.0] m/s, centripetal acceleration that keeps turning
        radius = rng.uniform(4.0, 10.0)
        speed = rng.uniform(0.8, 2.0)
        rate = speed / radius * (1.0 if rng.random() < 0.5 else -1.0)
        phase = rng.uniform(0.0, 2.0 * math.pi)
        center = start.copy()
        center[0] -= radius * math.cos(phase)
        center[1] -= radius * math.sin(phase)
        return {"motion": "circle", "center": _l(center), "radius_m": round(radius, 3),
                "angular_rate_rad_s": round(rate, 5), "phase_rad": round(phase, 5)}
    if choice < 0.8:
        n_pts = int(rng.integers(3, 6))
        pts = [start]
        for _ in range(n_pts - 1):
            pts.append(pts[-1] + _unit(rng, ndim) * rng.uniform(4.0, 10.0))
        return {"motion": "waypoints", "waypoints": [_l(p) for p in pts],
                "speed_m_s": round(float(rng.uniform(0.6, 1.8)), 3),
                "loop": bool(rng.random() < 0.5)}
    # the paper's kind: constant acceleration that turns the start velocity around,
    # keeping the goal's speed under about 2.5 m/s over the run
    v0 = _unit(rng, ndim) * rng.uniform(0.5, 1.2)
    acc = -v0 / DURATION_S * rng.uniform(0.8, 2.0) + _unit(rng, ndim) * rng.uniform(0.0, 0.06)
    return {"motion": "constant_acceleration", "position": _l(start), "velocity": _l(v0),
            "acceleration": _l(acc)}


# ------------------------------------------------------------------------ obstacles

def _goal_at(goal: dict[str, Any], ndim: int, t: float) -> tuple[np.ndarray, np.ndarray]:
    from apf_mav.scenario import Scenario

    scen = Scenario.from_dict({
        "name": "probe", "ndim": ndim, "duration_s": 1.0, "dt_s": 0.1,
        "robot": {"position": [0.0] * ndim}, "goal": goal})
    k = scen.goal.at(t)
    return k.pos, k.vel


def _aimed_obstacles(rng: np.random.Generator, robot: np.ndarray, goal: dict[str, Any],
                     n_obs: int) -> list[dict[str, Any]]:
    ndim = robot.size
    out: list[dict[str, Any]] = []
    attempts = 0
    while len(out) < n_obs and attempts < 20 * n_obs:
        attempts += 1
        t_c = rng.uniform(1.5, 0.5 * DURATION_S)
        g_pos, _ = _goal_at(goal, ndim, t_c)
        g0, _ = _goal_at(goal, ndim, 0.0)
        # the robot is expected near the goal once it has had time to close the gap
        reach = min(1.0, t_c * 0.5 * MAX_SPEED_M_S / max(float(np.linalg.norm(g0 - robot)), 1.0))
        p_c = robot + reach * (g_pos - robot)
        heading = g_pos - robot if reach < 1.0 else _goal_at(goal, ndim, t_c)[1]
        if float(np.linalg.norm(heading)) < 1e-6:
            heading = _unit(rng, ndim)
        heading = heading / float(np.linalg.norm(heading))
        p_c = p_c + _unit(rng, ndim) * rng.uniform(0.0, 0.8)  # near misses too
        kind = KINDS[int(rng.choice(3, p=[0.45, 0.3, 0.25]))]
        obs = _aimed_obstacle(rng, kind, p_c, heading, t_c, len(out) + 1)
        if _clear_at_start(obs, robot, g0):
            out.append(obs)
    return out


def _course(rng: np.random.Generator, kind: str, heading: np.ndarray) -> np.ndarray:
    ndim = heading.size
    if kind == "head_on":
        d = -heading + _unit(rng, ndim) * 0.15
    elif kind == "crossing":
        side = _unit(rng, ndim)
        side = side - float(side @ heading) * heading
        side = side / max(float(np.linalg.norm(side)), 1e-9)
        ang = rng.uniform(math.radians(60.0), math.radians(120.0))
        d = math.cos(ang) * heading + math.sin(ang) * side
    else:
        d = _unit(rng, ndim)
    return d / max(float(np.linalg.norm(d)), 1e-9)


def _aimed_obstacle(rng: np.random.Generator, kind: str, p_c: np.ndarray,
                    heading: np.ndarray, t_c: float, number: int) -> dict[str, Any]:
    ndim = p_c.size
    speed = rng.uniform(0.5, 3.0)
    vel = _course(rng, kind, heading) * speed
    acc = _unit(rng, ndim) * rng.uniform(0.0, 0.2)
    # q(t_c) = q0 + v t_c + a t_c^2 / 2 = p_c
    q0 = p_c - vel * t_c - 0.5 * acc * t_c * t_c
    obs: dict[str, Any] = {"id": f"obs{number}", "motion": "constant_acceleration",
                           "position": _l(q0), "velocity": _l(vel), "acceleration": _l(acc),
                           "shape": _shape(rng, ndim), "_kind": kind,
                           "_aim_t_s": round(float(t_c), 4), "_aim_point": _l(p_c)}
    return obs


def _shape(rng: np.random.Generator, ndim: int) -> dict[str, Any]:
    radius = float(rng.uniform(0.3, 1.5))
    if ndim == 2 and rng.random() < 0.3:
        n = int(rng.integers(3, 7))
        angles = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False) + rng.uniform(0.0, 1.0)
        verts = [[round(radius * math.cos(a), 4), round(radius * math.sin(a), 4)]
                 for a in angles]
        return {"type": "polygon", "vertices": verts}
    return {"type": "sphere", "radius": round(radius, 4)}


def _bound_radius(shape: dict[str, Any]) -> float:
    if shape["type"] == "sphere":
        return float(shape["radius"])
    return max(math.hypot(x, y) for x, y in shape["vertices"])


def _clear_at_start(obs: dict[str, Any], robot: np.ndarray, goal0: np.ndarray) -> bool:
    q0 = np.asarray(obs["position"])
    r = _bound_radius(obs["shape"])
    return bool(np.linalg.norm(q0 - robot) > r + ROBOT_RADIUS_M + 2.0
                and np.linalg.norm(q0 - goal0) > r + 1.0)


def _local_minimum(rng: np.random.Generator,
                   robot: np.ndarray) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Fig. 5: robot, obstacle, goal on one line, moving together along it."""
    ndim = robot.size
    line = _unit(rng, ndim, vertical_scale=0.0)
    gap = rng.uniform(8.0, 14.0)
    speed = rng.uniform(0.3, 1.0)
    goal0 = robot + line * gap
    goal = {"motion": "constant_acceleration", "position": _l(goal0),
            "velocity": _l(line * speed), "acceleration": _l(np.zeros(ndim))}
    radius = rng.uniform(0.8, 1.5)
    obs0 = robot + line * gap * rng.uniform(0.4, 0.6)
    obstacles = [{"id": "obs1", "motion": "constant_acceleration", "position": _l(obs0),
                  "velocity": _l(line * speed), "acceleration": _l(np.zeros(ndim)),
                  "shape": {"type": "sphere", "radius": round(float(radius), 4)},
                  "_kind": "local_minimum"}]
    return goal, obstacles


def _l(v: np.ndarray) -> list[float]:
    return [round(float(x), 4) for x in v]


def strip_private(scenario: dict[str, Any], planner: dict[str, Any]) -> dict[str, Any]:
    """A copy ready for ``Scenario.from_dict``: private ``_kind`` tags dropped, planner set."""
    out = dict(scenario)
    out["obstacles"] = [{k: v for k, v in o.items() if not k.startswith("_")}
                        for o in scenario["obstacles"]]
    out["planner"] = dict(planner)
    return out
