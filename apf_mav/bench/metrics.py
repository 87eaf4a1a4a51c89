"""Per-run metrics from a trajectory, and their aggregation per planner.

A run's trajectory is a set of arrays, one row per planner step (the columns of
``trajectory.csv``). The definitions follow ``summary.json`` (see DESIGN.md):

- ``collisions``: steps with a negative surface-to-surface clearance;
- ``captured``: position error below the capture radius and velocity error below the
  capture speed, held to the end; ``time_to_capture_s`` the first time from which it holds;
- ``final_*_error``: at the last step; the robot's acceleration is its velocity change over
  the last step divided by dt;
- ``path_length_m``: the sum of the step lengths;
- ``control_effort``: sum over steps of |a_k|^2 dt (m^2/s^3), a_k = (v_k - v_{k-1}) / dt,
  the realised acceleration, so every planner is charged the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Arrays of one run: t (k,), robot pos/vel (k, n), goal pos/vel/acc (k, n), clearance (k,)."""

    t_s: np.ndarray
    robot_pos_m: np.ndarray
    robot_vel_m_s: np.ndarray
    goal_pos_m: np.ndarray
    goal_vel_m_s: np.ndarray
    goal_acc_m_s2: np.ndarray
    clearance_m: np.ndarray


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """What one (scenario, planner) run scored."""

    scenario: str
    planner: str
    family: str
    ndim: int
    collisions: int
    min_clearance_m: float
    captured: bool
    time_to_capture_s: float | None
    final_velocity_error_m_s: float
    final_acceleration_error_m_s2: float
    path_length_m: float
    control_effort: float

    @property
    def success(self) -> bool:
        return self.captured and self.collisions == 0


def control_effort(t_s: np.ndarray, vel_m_s: np.ndarray) -> float:
    """sum |(v_k - v_{k-1}) / dt_k|^2 dt_k over the run, m^2/s^3."""
    dt = np.diff(t_s)
    if dt.size == 0:
        return 0.0
    dv = np.diff(vel_m_s, axis=0)
    ok = dt > 0.0
    acc_sq = np.sum(dv[ok] ** 2, axis=1) / dt[ok] ** 2
    return float(np.sum(acc_sq * dt[ok]))


def capture_time(t_s: np.ndarray, pos_err: np.ndarray, vel_err: np.ndarray,
                 capture_radius_m: float, capture_speed_m_s: float) -> float | None:
    """The first time from which both errors stay under their thresholds to the end."""
    inside = (pos_err < capture_radius_m) & (vel_err < capture_speed_m_s)
    if inside.size == 0 or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(t_s[first])


def summarize(traj: Trajectory, capture_radius_m: float,
              capture_speed_m_s: float) -> dict[str, float | int | bool | None]:
    """The summary.json quality fields plus control effort, from a trajectory."""
    pos_err = np.linalg.norm(traj.robot_pos_m - traj.goal_pos_m, axis=1)
    vel_err = np.linalg.norm(traj.robot_vel_m_s - traj.goal_vel_m_s, axis=1)
    t_cap = capture_time(traj.t_s, pos_err, vel_err, capture_radius_m, capture_speed_m_s)
    if traj.t_s.size >= 2:
        dt = float(traj.t_s[-1] - traj.t_s[-2])
        acc = (traj.robot_vel_m_s[-1] - traj.robot_vel_m_s[-2]) / dt
    else:
        acc = np.zeros(traj.robot_pos_m.shape[1])
    clear = traj.clearance_m[np.isfinite(traj.clearance_m)]
    return {
        "collisions": int(np.count_nonzero(clear < 0.0)),
        "min_clearance_m": float(np.min(clear)) if clear.size else math.inf,
        "captured": t_cap is not None,
        "time_to_capture_s": t_cap,
        "final_velocity_error_m_s": float(vel_err[-1]),
        "final_acceleration_error_m_s2": float(np.linalg.norm(acc - traj.goal_acc_m_s2[-1])),
        "path_length_m": float(np.sum(np.linalg.norm(np.diff(traj.robot_pos_m, axis=0),
                                                     axis=1))),
        "control_effort": control_effort(traj.t_s, traj.robot_vel_m_s),
    }


def _median(values: Sequence[float]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(vals)) if vals else None


def aggregate(runs: Sequence[RunMetrics]) -> dict[str, float | int | None]:
    """The per-planner quality block of bench.json from that planner's runs.

    Clearances are over all runs (a run without obstacles in reach has a large finite
    clearance; an infinite one, no obstacle at all, is left out of the percentiles);
    the capture time is the median over the captured runs only (``None`` if none).
    """
    if not runs:
        raise ValueError("aggregate needs at least one run")
    clear = [r.min_clearance_m for r in runs if math.isfinite(r.min_clearance_m)]
    out: dict[str, float | int | None] = {
        "success_rate": sum(r.success for r in runs) / len(runs),
        "collision_rate": sum(r.collisions > 0 for r in runs) / len(runs),
        "min_clearance_m_median": _median(clear),
        "min_clearance_m_p5": float(np.percentile(clear, 5)) if clear else None,
        "time_to_capture_s_median": _median([r.time_to_capture_s for r in runs
                                             if r.time_to_capture_s is not None]),
        "final_velocity_error_m_s_median": _median([r.final_velocity_error_m_s for r in runs]),
        "final_acceleration_error_m_s2_median": _median(
            [r.final_acceleration_error_m_s2 for r in runs]),
        "path_length_m_median": _median([r.path_length_m for r in runs]),
        "control_effort_median": _median([r.control_effort for r in runs]),
        "n_runs": len(runs),
    }
    return out
