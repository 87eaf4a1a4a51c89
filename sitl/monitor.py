"""The world's referee: clearance, collisions and capture, from the vehicles' true state.

Pure (numpy only, no clock, no I/O): :class:`Monitor` is stepped by the world at its own
rate with the true state of every vehicle and the scenario time, and accumulates what
``summary.json`` reports (``shared/DESIGN.md``). Frames: local NED metres. For a 2-D
scenario only the horizontal components (north, east) = the paper's (x1, x2) count: a
multicopter flying a 2-D scenario at some altitude is compared in the horizontal plane,
and a polygon obstacle in a 3-D scenario is a vertical prism.

Every definition (clearance, contact = clearance ``<= 0``, captured, the final errors,
the trajectory header) is :mod:`apf_mav.outcome`'s, the same code the offline runner and
the benchmark score with; the monitor adds other vehicles as obstacles (their
discs/spheres) in multi-vehicle runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from apf_mav.outcome import (
    ObstacleShapes,
    OutcomeTracker,
    clearance_rows,
    in_contact,
    polygon_signed_distance,
    trajectory_columns,
)
from apf_mav.scenario import Kinematics, Motion, ObstacleWorld, PolygonShape, Scenario

# ---------------------------------------------------------------------------- geometry


def signed_distance_to_polygon(point_xy: np.ndarray, vertices_xy: np.ndarray) -> float:
    """Signed distance (m) from a point to a simple polygon's boundary: > 0 outside,
    < 0 inside, 0 on it (:func:`apf_mav.outcome.polygon_signed_distance`)."""
    return float(polygon_signed_distance(np.asarray(point_xy, float)[:2], vertices_xy)[0])


def obstacle_clearance(robot_pos: np.ndarray, robot_radius_m: float,
                       obstacle: ObstacleWorld, obstacle_pos: np.ndarray) -> float:
    """Surface-to-surface clearance (m) between the robot and one obstacle.

    ``robot_pos`` and ``obstacle_pos`` have the scenario's ndim components. A sphere
    obstacle: ``|q - q_o| - r - r_o``; a polygon (vertices relative to ``obstacle_pos``,
    horizontal): the signed distance to its boundary minus ``r``.
    """
    shape = obstacle.shape
    shapes = (ObstacleShapes(np.zeros(1), (np.asarray(shape.vertices, float),))
              if isinstance(shape, PolygonShape) else ObstacleShapes.spheres(
                  np.array([shape.radius])))
    q = np.asarray(robot_pos, float)
    return float(clearance_rows(q[None, :], robot_radius_m,
                                np.asarray(obstacle_pos, float).reshape(1, 1, -1), shapes)[0, 0])


def vehicle_clearance(pos_a: np.ndarray, radius_a_m: float,
                      pos_b: np.ndarray, radius_b_m: float) -> float:
    """Surface-to-surface clearance (m) between two vehicles' discs/spheres."""
    shapes = ObstacleShapes.spheres(np.array([radius_b_m], float))
    return float(clearance_rows(np.asarray(pos_a, float)[None, :], radius_a_m,
                                np.asarray(pos_b, float).reshape(1, 1, -1), shapes)[0, 0])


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
    tracker: OutcomeTracker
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
        if scenario.reactive:
            raise ValueError(f"scenario {scenario.name!r} has chaser obstacles, which react to "
                             "the robot; the SITL world does not fly them (the offline runner "
                             "and the benchmark do)")
        self.scenario = scenario
        self.ndim = scenario.ndim
        self._vehicle_clearance = vehicle_clearance
        self._record_rows = record_rows
        spec = scenario.spec
        self._shapes = scenario.shapes()
        self._records = {v.name: _VehicleRecord(v, OutcomeTracker(spec.capture_radius_m,
                                                                  spec.capture_speed_m_s))
                         for v in vehicles}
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
        q = all_pos[rec.plan.name]
        v = np.asarray(truth.vel_ned_m_s, float)[:n]
        goal = rec.plan.goal.at(t_s)
        obs_pos = np.array([k.pos for k in obs_states], float).reshape(1, -1, n)
        clear = list(clearance_rows(q, rec.plan.radius_m, obs_pos, self._shapes)[0])
        if self._vehicle_clearance:
            clear += [vehicle_clearance(q, rec.plan.radius_m, p, self._records[other].plan.radius_m)
                      for other, p in all_pos.items() if other != rec.plan.name]
        min_clear = min(clear) if clear else math.inf
        captured_now = rec.tracker.add(t_s, q, v, goal.pos, goal.vel, goal.acc, min_clear)
        now = rec.tracker.outcome()
        e_a = now.final_acceleration_error_m_s2
        step = VehicleStep(q, v, goal, float(now.final_position_error_m or 0.0),
                           float(now.final_velocity_error_m_s or 0.0),
                           math.nan if e_a is None else e_a, min_clear,
                           bool(in_contact(min_clear)), captured_now)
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
        """The offline runner's summary fields for one vehicle (``shared/DESIGN.md``),
        by :class:`apf_mav.outcome.OutcomeTracker`."""
        out = self._records[name].tracker.outcome().summary(self.scenario.name, planner)
        out["duration_s"] = float(duration_s)
        return out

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
        """The header of ``trajectory.csv`` (:func:`apf_mav.outcome.trajectory_columns`).
        The world cannot see the companion's force or repulsion count: those columns hold
        ``nan``."""
        return list(trajectory_columns(len(self.scenario.obstacles)))

    def trajectory_rows(self, name: str) -> list[list[float]]:
        return self._records[name].rows


def _pad3(x: np.ndarray) -> list[float]:
    out = [0.0, 0.0, 0.0]
    for i, xi in enumerate(np.asarray(x, float)[:3]):
        out[i] = float(xi)
    return out
