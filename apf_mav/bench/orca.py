"""ORCA (optimal reciprocal collision avoidance) as the alternative a user would pick.

Uses the RVO2 library through the ``pyrvo`` wheel (``pip install apf-mav[orca]``). RVO2 is
two-dimensional, so ORCA runs the 2-D scenarios only. Each step:

- the robot's *preferred velocity* is a pursuit law, ``v_pref = v_g + k_p (q_g - q)``,
  limited to the robot's maximum speed (ORCA itself only avoids; it needs a preferred
  velocity from somewhere, and this is the natural one for a moving goal);
- every moving obstacle is an RVO2 agent placed at its true position with its true
  velocity (and that velocity as its preferred one; chasers stepped towards the robot as in
  the offline runner); a moving polygon is its circumscribed circle; a polygon that never
  moves is an RVO2 static obstacle (its own polygon, which ORCA avoids exactly);
- ORCA's new velocity for the robot is then limited by the same acceleration and speed
  limits as the potential-field planners, and the robot flies it for one step, exactly as
  in the offline runner (``q += v dt``).

RVO2 assumes every agent is reciprocal: it leaves half of each avoidance to the other agent.
The obstacles here do not avoid, so ORCA takes only half the evasive action it needs; the
``safety_margin_m`` added to the robot's radius (tuned like the other planners' gains) is
the usual remedy. This is a property of ORCA against non-cooperative obstacles, reported as
such in the benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.outcome import Outcome, summarize
from apf_mav.scenario import ConstantAcceleration, PolygonShape, Waypoints
from apf_mav.sim.obstacles import ObstacleStates, truth_trajectory


@dataclass(frozen=True, slots=True)
class OrcaParams:
    """ORCA's settings: pursuit gain, horizons, neighbourhood, radius margin."""

    k_p_per_s: float = 1.0
    time_horizon_s: float = 4.0
    neighbor_dist_m: float = 15.0
    max_neighbors: int = 10
    safety_margin_m: float = 0.1


def available() -> tuple[bool, str]:
    """(True, version) when pyrvo imports, else (False, why not)."""
    try:
        import pyrvo  # noqa: F401
    except ImportError as exc:
        return False, f"pyrvo not importable: {exc} (pip install 'apf-mav[orca]')"
    from importlib.metadata import PackageNotFoundError, version

    try:
        return True, f"pyrvo {version('pyrvo')} (RVO2 library bindings)"
    except PackageNotFoundError:
        return True, "pyrvo (version unknown)"


def _clip(x: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(x))
    return x * (limit / n) if n > limit else x


def _never_moves(spec: Any) -> bool:
    if isinstance(spec, ConstantAcceleration):
        return not any(spec.velocity or []) and not any(spec.acceleration or [])
    return isinstance(spec, Waypoints) and len(spec.waypoints) == 1


def _static_polygon(scenario: Any, k: int) -> np.ndarray | None:
    """Absolute counter-clockwise vertices of obstacle ``k`` if it is a still polygon."""
    obs = scenario.obstacles[k]
    if not isinstance(obs.shape, PolygonShape) or not _never_moves(obs.motion.spec):
        return None
    verts = np.asarray(obs.shape.vertices, float) + obs.motion.at(0.0).pos[:2]
    x, y = verts[:, 0], verts[:, 1]
    area2 = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    out: np.ndarray = verts if area2 > 0.0 else verts[::-1]
    return out


def run_orca(scenario: Any, params: OrcaParams, max_speed_m_s: float,
             max_accel_m_s2: float) -> Outcome:
    """Run one 2-D scenario closed loop with ORCA; its outcome (:mod:`apf_mav.outcome`)."""
    import pyrvo

    spec = scenario.spec
    if spec.ndim != 2:
        raise ValueError("ORCA (RVO2) is 2-D only; this scenario is 3-D")
    dt = spec.dt_s
    r_rob = spec.robot.radius_m
    steps = round(spec.duration_s / dt)
    q = np.asarray(spec.robot.position, float)
    v = np.asarray(spec.robot.velocity or [0.0, 0.0], float)
    sim = pyrvo.RVOSimulator(dt, params.neighbor_dist_m, params.max_neighbors,
                             params.time_horizon_s, params.time_horizon_s,
                             r_rob + params.safety_margin_m, max_speed_m_s)
    sim.add_agent(tuple(q))
    states = ObstacleStates(scenario)
    first = states.at(0.0, q)
    agents: list[int] = []        # obstacle index of each RVO2 agent after the robot
    for k, obs in enumerate(scenario.obstacles):
        poly = _static_polygon(scenario, k)
        if poly is not None:
            sim.add_obstacle([tuple(p) for p in poly])
            continue
        sim.add_agent(tuple(first[k].pos), params.neighbor_dist_m, params.max_neighbors,
                      params.time_horizon_s, params.time_horizon_s, obs.radius_m, 1e3)
        agents.append(k)
    sim.process_obstacles()
    rows: dict[str, list[Any]] = {k: [] for k in ("t", "q", "v", "o")}
    kin = first
    for step in range(steps + 1):
        t = step * dt
        g = scenario.goal.at(t)
        if step:
            kin = states.at(t, q)
        rows["t"].append(t)
        rows["q"].append(q.copy())
        rows["v"].append(v.copy())
        rows["o"].append(np.array([k.pos for k in kin]).reshape(len(kin), 2))
        if step == steps:
            break
        sim.set_agent_position(0, tuple(q))
        sim.set_agent_velocity(0, tuple(v))
        sim.set_agent_pref_velocity(0, tuple(_clip(g.vel + params.k_p_per_s * (g.pos - q),
                                                   max_speed_m_s)))
        for idx, k in enumerate(agents, start=1):
            sim.set_agent_position(idx, tuple(kin[k].pos))
            sim.set_agent_velocity(idx, tuple(kin[k].vel))
            sim.set_agent_pref_velocity(idx, tuple(kin[k].vel))
        sim.do_step()
        new_v = sim.get_agent_velocity(0)
        v_orca = np.array([new_v.x, new_v.y])
        v = _clip(v + _clip(v_orca - v, max_accel_m_s2 * dt), max_speed_m_s)
        q = q + v * dt
    traj = truth_trajectory(scenario, np.asarray(rows["t"]), np.asarray(rows["q"]),
                            np.asarray(rows["v"]), np.stack(rows["o"]))
    return summarize(traj, spec.capture_radius_m, spec.capture_speed_m_s)


__all__ = ["OrcaParams", "available", "run_orca"]
