"""The world's referee: clearance, collisions and capture, from the vehicles' true state.

Pure (numpy only, no clock, no I/O): :class:`Monitor` is stepped by the world at its own
rate with the true state of every vehicle and the scenario time, and accumulates what
``summary.json`` reports (``shared/DESIGN.md``). Frames: local NED metres. For a 2-D
scenario only the horizontal components (north, east) = the paper's (x1, x2) count: a
multicopter flying a 2-D scenario at some altitude is compared in the horizontal plane,
and a polygon obstacle in a 3-D scenario is a vertical prism.

Definitions (the same as the offline runner's):

- clearance: surface-to-surface distance between the robot's disc/sphere (radius from the
  scenario) and an obstacle (sphere/circle or convex polygon) or another vehicle's
  disc/sphere; negative when they overlap.
- collisions: the number of monitor steps at which a vehicle's smallest clearance is
  <= 0 (in contact).
- captured: position error below the scenario's capture radius and velocity error below
  its capture speed, held from ``time_to_capture_s`` to the end of the run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from apf_mav.scenario import Kinematics, Motion, ObstacleWorld, PolygonShape, Scenario

# ---------------------------------------------------------------------------- geometry


def signed_distance_to_polygon(point_xy: np.ndarray, vertices_xy: np.ndarray) -> float:
    """Signed distance (m) from a point to a simple polygon's boundary: > 0 outside,
    < 0 inside, 0 on it.

    Parameters
    ----------
    point_xy : (2,) the point, horizontal (north, east) metres.
    vertices_xy : (v, 2) absolute vertex positions, in order (either winding), v >= 3.
    """
    p = np.asarray(point_xy, float)[:2]
    v = np.asarray(vertices_xy, float)
    a = v
    b = np.roll(v, -1, axis=0)
    ab = b - a
    ap = p - a
    denom = np.einsum("ij,ij->i", ab, ab)
    u = np.clip(np.einsum("ij,ij->i", ap, ab) / np.where(denom > 0.0, denom, 1.0), 0.0, 1.0)
    closest = a + u[:, None] * ab
    dist = float(np.min(np.linalg.norm(p - closest, axis=1)))
    # Crossing-number inside test (ray towards +x).
    crosses = ((a[:, 1] > p[1]) != (b[:, 1] > p[1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (p[1] - a[:, 1]) * ab[:, 0] / ab[:, 1]
    inside = bool(np.count_nonzero(crosses & (p[0] < x_at)) % 2)
    return -dist if inside else dist


def obstacle_clearance(robot_pos: np.ndarray, robot_radius_m: float,
                       obstacle: ObstacleWorld, obstacle_pos: np.ndarray) -> float:
    """Surface-to-surface clearance (m) between the robot and one obstacle.

    ``robot_pos`` and ``obstacle_pos`` have the scenario's ndim components. A sphere
    obstacle: ``|q - q_o| - r - r_o``; a polygon (vertices relative to ``obstacle_pos``,
    horizontal): the signed distance to its boundary minus ``r``.
    """
    if isinstance(obstacle.shape, PolygonShape):
        verts = np.asarray(obstacle.shape.vertices, float) + np.asarray(obstacle_pos, float)[:2]
        return signed_distance_to_polygon(robot_pos[:2], verts) - robot_radius_m
    gap = float(np.linalg.norm(np.asarray(robot_pos, float) - np.asarray(obstacle_pos, float)))
    return gap - robot_radius_m - obstacle.shape.radius


def vehicle_clearance(pos_a: np.ndarray, radius_a_m: float,
                      pos_b: np.ndarray, radius_b_m: float) -> float:
    """Surface-to-surface clearance (m) between two vehicles' discs/spheres."""
    gap = float(np.linalg.norm(np.asarray(pos_a, float) - np.asarray(pos_b, float)))
    return gap - radius_a_m - radius_b_m


# ---------------------------------------------------------------------------- monitor


@dataclass(frozen=True, slots=True)
class VehiclePlan:
    """One vehicle of the world: its name, start, goal motion and radius.

    ``start_pos`` has the scenario's ndim components (local NED metres); the vehicle's
    autopilot is started there so the world and the vehicle share the local NED origin.
    """

    name: str
    start_pos: np.ndarray
    goal: Motion
    radius_m: float


@dataclass(frozen=True, slots=True)
class TruthSample:
    """A vehicle's true state in local NED: each array of shape (3,)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray


@dataclass(frozen=True, slots=True)
class VehicleStep:
    """What the monitor saw of one vehicle at one step (ndim components)."""

    pos: np.ndarray
    vel: np.ndarray
    goal: Kinematics
    position_error_m: float
    velocity_error_m_s: float
    acceleration_error_m_s2: float
    min_clearance_m: float
    in_contact: bool
    captured_now: bool


@dataclass(slots=True)
class _VehicleRecord:
    plan: VehiclePlan
    steps: int = 0
    collisions: int = 0
    min_clearance_m: float = math.inf
    captured_since_s: float | None = None
    path_length_m: float = 0.0
    max_speed_m_s: float = 0.0
    last_pos: np.ndarray | None = None
    last: VehicleStep | None = None
    rows: list[list[float]] = field(default_factory=list)


class Monitor:
    """Clearance, collision and capture bookkeeping for one run (pure, single-threaded).

    Parameters
    ----------
    scenario : the loaded scenario (obstacle motions and shapes, capture criterion).
    vehicles : the vehicles to watch; each one's goal and radius.
    vehicle_clearance : also count other vehicles as obstacles (multi-vehicle runs).
    record_rows : keep one trajectory row per step per vehicle (``trajectory_rows``).
    """

    def __init__(self, scenario: Scenario, vehicles: Sequence[VehiclePlan], *,
                 vehicle_clearance: bool = True, record_rows: bool = True) -> None:
        if not vehicles:
            raise ValueError("the monitor needs at least one vehicle")
        self.scenario = scenario
        self.ndim = scenario.ndim
        self._vehicle_clearance = vehicle_clearance
        self._record_rows = record_rows
        self._records = {v.name: _VehicleRecord(v) for v in vehicles}
        self.last_t_s = 0.0
        self.steps = 0

    @property
    def vehicle_names(self) -> list[str]:
        return list(self._records)

    def step(self, t_s: float, truths: Mapping[str, TruthSample]) -> dict[str, VehicleStep]:
        """Account one monitor step at scenario time ``t_s`` (s) with every vehicle's truth."""
        n = self.ndim
        obs_states = [o.motion.at(t_s) for o in self.scenario.obstacles]
        pos = {name: np.asarray(truths[name].pos_ned_m, float)[:n] for name in self._records}
        out: dict[str, VehicleStep] = {}
        for name, rec in self._records.items():
            out[name] = self._step_vehicle(rec, t_s, truths[name], pos, obs_states)
        self.last_t_s = t_s
        self.steps += 1
        return out

    def _step_vehicle(self, rec: _VehicleRecord, t_s: float, truth: TruthSample,
                      all_pos: Mapping[str, np.ndarray],
                      obs_states: Sequence[Kinematics]) -> VehicleStep:
        n = self.ndim
        spec = self.scenario.spec
        q = all_pos[rec.plan.name]
        v = np.asarray(truth.vel_ned_m_s, float)[:n]
        a = np.asarray(truth.acc_ned_m_s2, float)[:n]
        goal = rec.plan.goal.at(t_s)
        clear = [obstacle_clearance(q, rec.plan.radius_m, o, k.pos)
                 for o, k in zip(self.scenario.obstacles, obs_states, strict=True)]
        if self._vehicle_clearance:
            clear += [vehicle_clearance(q, rec.plan.radius_m, p, self._records[other].plan.radius_m)
                      for other, p in all_pos.items() if other != rec.plan.name]
        min_clear = min(clear) if clear else math.inf
        e_q = float(np.linalg.norm(goal.pos - q))
        e_v = float(np.linalg.norm(goal.vel - v))
        e_a = float(np.linalg.norm(goal.acc - a))
        captured_now = e_q < spec.capture_radius_m and e_v < spec.capture_speed_m_s
        step = VehicleStep(q, v, goal, e_q, e_v, e_a, min_clear, min_clear <= 0.0, captured_now)
        rec.steps += 1
        rec.collisions += int(step.in_contact)
        rec.min_clearance_m = min(rec.min_clearance_m, min_clear)
        if not captured_now:
            rec.captured_since_s = None
        elif rec.captured_since_s is None:
            rec.captured_since_s = t_s
        if rec.last_pos is not None:
            rec.path_length_m += float(np.linalg.norm(q - rec.last_pos))
        rec.last_pos = q
        rec.max_speed_m_s = max(rec.max_speed_m_s, float(np.linalg.norm(v)))
        rec.last = step
        if self._record_rows:
            rec.rows.append(self._row(t_s, truth, goal, min_clear, obs_states))
        return step

    def _row(self, t_s: float, truth: TruthSample, goal: Kinematics, min_clear: float,
             obs_states: Sequence[Kinematics]) -> list[float]:
        q = np.asarray(truth.pos_ned_m, float)
        v = np.asarray(truth.vel_ned_m_s, float)
        nan = math.nan
        row = [t_s, *q[:3], *v[:3], *_pad3(goal.pos), *_pad3(goal.vel), nan, nan, nan,
               min_clear, nan]
        for k in obs_states:
            row += _pad3(k.pos)
        return [float(x) for x in row]

    # -------------------------------------------------------------------- results

    def vehicle_summary(self, name: str, planner: str, duration_s: float) -> dict[str, Any]:
        """The offline runner's summary fields for one vehicle (``shared/DESIGN.md``)."""
        rec = self._records[name]
        last = rec.last
        captured = rec.captured_since_s is not None
        return {
            "scenario": self.scenario.name,
            "planner": planner,
            "duration_s": float(duration_s),
            "collisions": int(rec.collisions),
            "min_clearance_m": _finite_or_none(rec.min_clearance_m),
            "captured": bool(captured),
            "time_to_capture_s": rec.captured_since_s if captured else None,
            "final_position_error_m": last.position_error_m if last else None,
            "final_velocity_error_m_s": last.velocity_error_m_s if last else None,
            "final_acceleration_error_m_s2": last.acceleration_error_m_s2 if last else None,
            "path_length_m": float(rec.path_length_m),
            "max_speed_m_s": float(rec.max_speed_m_s),
        }

    def summary(self, planner: str, duration_s: float) -> dict[str, Any]:
        """``summary.json``: the offline runner's fields.

        With one vehicle, exactly that vehicle's summary. With several, the same fields
        aggregated over the fleet (collisions summed, clearance the minimum, captured only
        if all are, the latest capture time, the worst final errors, path lengths summed,
        the highest speed), plus ``vehicles``: each vehicle's own summary by name.
        """
        per = {name: self.vehicle_summary(name, planner, duration_s) for name in self._records}
        if len(per) == 1:
            return next(iter(per.values()))
        vals = list(per.values())

        def worst(key: str) -> float | None:
            xs = [v[key] for v in vals if v[key] is not None]
            return max(xs) if xs else None

        clears = [v["min_clearance_m"] for v in vals if v["min_clearance_m"] is not None]
        captured = all(v["captured"] for v in vals)
        return {
            "scenario": self.scenario.name,
            "planner": planner,
            "duration_s": float(duration_s),
            "collisions": sum(v["collisions"] for v in vals),
            "min_clearance_m": min(clears) if clears else None,
            "captured": captured,
            "time_to_capture_s": worst("time_to_capture_s") if captured else None,
            "final_position_error_m": worst("final_position_error_m"),
            "final_velocity_error_m_s": worst("final_velocity_error_m_s"),
            "final_acceleration_error_m_s2": worst("final_acceleration_error_m_s2"),
            "path_length_m": sum(v["path_length_m"] for v in vals),
            "max_speed_m_s": max(v["max_speed_m_s"] for v in vals),
            "vehicles": per,
        }

    def trajectory_header(self) -> list[str]:
        """The header of ``trajectory.csv`` (``shared/DESIGN.md``). The world cannot see
        the companion's force or repulsion count: those columns hold ``nan``."""
        cols = ["t", "robot_x", "robot_y", "robot_z", "robot_vx", "robot_vy", "robot_vz",
                "goal_x", "goal_y", "goal_z", "goal_vx", "goal_vy", "goal_vz",
                "force_x", "force_y", "force_z", "min_clearance_m", "repulsing"]
        for k in range(len(self.scenario.obstacles)):
            cols += [f"obs{k + 1}_x", f"obs{k + 1}_y", f"obs{k + 1}_z"]
        return cols

    def trajectory_rows(self, name: str) -> list[list[float]]:
        return self._records[name].rows


def _pad3(x: np.ndarray) -> list[float]:
    out = [0.0, 0.0, 0.0]
    for i, xi in enumerate(np.asarray(x, float)[:3]):
        out[i] = float(xi)
    return out


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
