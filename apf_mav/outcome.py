"""The outcome of a run: the one definition of what ``summary.json`` reports.

Pure (numpy only, no clock, no I/O). The offline runner (``apf_mav.sim.runner``), the
SITL world's referee (``sitl.monitor``) and the benchmark (``apf_mav.bench``) all score a
run with this module, from the *true* states (never from what the planner believed):

- **clearance**: surface-to-surface distance (m) between the robot's disc/sphere and an
  obstacle's sphere/circle or convex polygon (a vertical prism in 3-D; only the
  horizontal components count for it), negative when they overlap
  (:func:`clearance_rows`);
- **contact / collision**: a row is in contact when its smallest clearance is
  ``<= 0`` (:data:`CONTACT_CLEARANCE_M`); ``collisions`` counts such rows. Touching
  counts: the safety filter's promise is a strictly positive gap (its barrier keeps
  ``d >= D_s > r_robot + r_obstacle``), so a zero gap is already a broken promise, and a
  referee that errs should err towards reporting contact. An infinite clearance (nothing
  to hit) is never contact;
- **captured**: position error below the capture radius *and* velocity error below the
  capture speed (both strict), held from ``time_to_capture_s`` to the last row
  (DESIGN.md);
- **final acceleration error**: ``|a_robot - a_goal|`` at the last row, where
  ``a_robot`` is the robot's *realised* acceleration over the last step, the backward
  difference ``(v_N - v_{N-1}) / (t_N - t_{N-1})`` of the recorded velocity (so every
  planner, and the world's true vehicle, is charged the same way);
- **path length** (sum of step lengths), **max speed**, and the benchmark's **control
  effort** ``sum |(v_k - v_{k-1}) / dt_k|^2 dt_k`` (m^2/s^3).

:class:`OutcomeTracker` accumulates these in O(1) memory, a row or a block of rows at a
time (the world feeds it one row per monitor step; the runner and the benchmark feed a
whole trajectory at once through :func:`summarize`): one implementation for both.

``trajectory.csv``'s header is :func:`trajectory_columns`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: A row is in contact when its smallest clearance is at most this (m).
CONTACT_CLEARANCE_M = 0.0

#: DESIGN.md's ``trajectory.csv`` columns before the per-obstacle ``obs<N>_x, _y, _z``.
TRAJECTORY_BASE_COLUMNS = (
    "t", "robot_x", "robot_y", "robot_z", "robot_vx", "robot_vy", "robot_vz",
    "goal_x", "goal_y", "goal_z", "goal_vx", "goal_vy", "goal_vz",
    "force_x", "force_y", "force_z", "min_clearance_m", "repulsing",
)

#: ``summary.json``'s keys (DESIGN.md), in order.
SUMMARY_KEYS = (
    "scenario", "planner", "duration_s", "collisions", "min_clearance_m", "captured",
    "time_to_capture_s", "final_position_error_m", "final_velocity_error_m_s",
    "final_acceleration_error_m_s2", "path_length_m", "max_speed_m_s",
)


def trajectory_columns(n_obstacles: int) -> tuple[str, ...]:
    """DESIGN.md's ``trajectory.csv`` header for ``n_obstacles`` obstacles."""
    extra = tuple(f"obs{k}_{ax}" for k in range(1, n_obstacles + 1) for ax in "xyz")
    return TRAJECTORY_BASE_COLUMNS + extra


def in_contact(clearance_m: float | Array) -> Any:
    """True where the clearance is ``<= CONTACT_CLEARANCE_M`` (elementwise for arrays)."""
    return np.asarray(clearance_m) <= CONTACT_CLEARANCE_M


# ---------------------------------------------------------------------------- geometry


@dataclass(frozen=True, slots=True)
class ObstacleShapes:
    """The obstacles' shapes: sphere radii (m,) and, per obstacle, ``None`` or the (v, 2)
    vertices of a convex polygon relative to the obstacle's position (x-y, m)."""

    radii_m: Array
    polygons: tuple[Array | None, ...]

    @classmethod
    def spheres(cls, radii_m: Array) -> ObstacleShapes:
        r = np.asarray(radii_m, float).reshape(-1)
        return cls(r, (None,) * r.size)

    def __len__(self) -> int:
        return int(self.radii_m.size)


def polygon_signed_distance(points_xy: Array, vertices_xy: Array) -> Array:
    """Signed distance (m) from each point to a simple polygon's boundary: > 0 outside,
    < 0 inside, 0 on it.

    Parameters
    ----------
    points_xy : (k, 2) query points (horizontal: north, east), m.
    vertices_xy : (v, 2) absolute vertex positions, in order (either winding), v >= 3.
    """
    p = np.asarray(points_xy, float).reshape(-1, 2)
    a = np.asarray(vertices_xy, float)
    b = np.roll(a, -1, axis=0)
    ab = b - a                                             # (v, 2)
    ap = p[:, None, :] - a[None, :, :]                     # (k, v, 2)
    denom = np.einsum("ij,ij->i", ab, ab)
    u = np.einsum("kij,ij->ki", ap, ab) / np.where(denom > 0.0, denom, 1.0)
    u = np.clip(u, 0.0, 1.0)
    gap = ap - u[:, :, None] * ab[None, :, :]
    dist = np.sqrt(np.min(np.einsum("kij,kij->ki", gap, gap), axis=1))
    # crossing-number inside test (ray towards +x)
    py = p[:, 1:2]
    crosses = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[None, :, 0] + (py - a[None, :, 1]) * ab[None, :, 0] / ab[None, :, 1]
    inside = np.count_nonzero(crosses & (p[:, 0:1] < x_at), axis=1) % 2 == 1
    return np.where(inside, -dist, dist)


def clearance_rows(robot_pos_m: Array, robot_radius_m: float, obstacle_pos_m: Array,
                   shapes: ObstacleShapes) -> Array:
    """Clearance (m) of the robot to every obstacle at every row, (k, m).

    Parameters
    ----------
    robot_pos_m : (k, n) robot centres.
    robot_radius_m : the robot's radius.
    obstacle_pos_m : (k, m, n) obstacles' positions (sphere centre, polygon origin).
    shapes : the m obstacles' shapes.
    """
    q = np.asarray(robot_pos_m, float)
    q = q.reshape(1, -1) if q.ndim == 1 else q
    obs = np.asarray(obstacle_pos_m, float)
    k, m = q.shape[0], len(shapes)
    if m == 0:
        return np.zeros((k, 0))
    obs = obs.reshape(k, m, q.shape[1])
    gap = np.linalg.norm(q[:, None, :] - obs, axis=2) - shapes.radii_m[None, :]
    for j, verts in enumerate(shapes.polygons):
        if verts is None:
            continue
        # the polygon is a prism: each row's vertices are offset by the obstacle's x-y
        rel = q[:, :2] - obs[:, j, :2]
        gap[:, j] = polygon_signed_distance(rel, np.asarray(verts, float))
    return gap - float(robot_radius_m)


def min_clearance(clearances: Array) -> Array:
    """The smallest clearance per row of a (k, m) array; ``inf`` for no obstacle."""
    c = np.asarray(clearances, float)
    if c.ndim == 1:
        c = c.reshape(1, -1)
    return np.min(c, axis=1) if c.shape[1] else np.full(c.shape[0], math.inf)


# ---------------------------------------------------------------------------- outcome


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Arrays of one run, one row per step: t (k,), robot pos/vel (k, n), goal
    pos/vel/acc (k, n), the smallest clearance (k,) (``inf`` without obstacles)."""

    t_s: Array
    robot_pos_m: Array
    robot_vel_m_s: Array
    goal_pos_m: Array
    goal_vel_m_s: Array
    goal_acc_m_s2: Array
    clearance_m: Array


@dataclass(frozen=True, slots=True)
class Outcome:
    """What a run scored (see the module docstring for each definition).

    ``min_clearance_m`` is ``None`` when there was never anything to hit; the final errors
    are ``None`` before the first row, the acceleration error before the second.
    """

    steps: int
    duration_s: float
    collisions: int
    min_clearance_m: float | None
    captured: bool
    time_to_capture_s: float | None
    final_position_error_m: float | None
    final_velocity_error_m_s: float | None
    final_acceleration_error_m_s2: float | None
    path_length_m: float
    max_speed_m_s: float
    control_effort: float

    @property
    def success(self) -> bool:
        """Captured with no collision."""
        return self.captured and self.collisions == 0

    def summary(self, scenario: str, planner: str) -> dict[str, Any]:
        """``summary.json`` (DESIGN.md's keys, :data:`SUMMARY_KEYS`)."""
        return {"scenario": scenario, "planner": planner, "duration_s": self.duration_s,
                "collisions": self.collisions, "min_clearance_m": self.min_clearance_m,
                "captured": self.captured, "time_to_capture_s": self.time_to_capture_s,
                "final_position_error_m": self.final_position_error_m,
                "final_velocity_error_m_s": self.final_velocity_error_m_s,
                "final_acceleration_error_m_s2": self.final_acceleration_error_m_s2,
                "path_length_m": self.path_length_m, "max_speed_m_s": self.max_speed_m_s}


class OutcomeTracker:
    """Accumulates a run's :class:`Outcome` row by row or block by block, O(1) memory.

    Rows must come in time order. Feeding a trajectory in one block or in any split gives
    the same outcome (up to floating-point summation order).
    """

    def __init__(self, capture_radius_m: float, capture_speed_m_s: float) -> None:
        if not (capture_radius_m > 0.0 and capture_speed_m_s > 0.0):
            raise ValueError("capture radius and speed must be > 0, got "
                             f"{capture_radius_m!r}, {capture_speed_m_s!r}")
        self.capture_radius_m = float(capture_radius_m)
        self.capture_speed_m_s = float(capture_speed_m_s)
        self.steps = 0
        self._collisions = 0
        self._min_clear = math.inf
        self._captured_since: float | None = None
        self._path = 0.0
        self._max_speed = 0.0
        self._effort = 0.0
        self._last_t = math.nan
        self._last_pos: Array | None = None
        self._last_vel: Array | None = None
        self._final: tuple[float, float, float | None] | None = None

    def add(self, t_s: float, robot_pos_m: Array, robot_vel_m_s: Array, goal_pos_m: Array,
            goal_vel_m_s: Array, goal_acc_m_s2: Array, clearance_m: float) -> bool:
        """Account one row; returns whether it is captured (both errors under threshold)."""
        return bool(self.extend(Trajectory(
            np.array([t_s], float), np.asarray(robot_pos_m, float)[None, :],
            np.asarray(robot_vel_m_s, float)[None, :], np.asarray(goal_pos_m, float)[None, :],
            np.asarray(goal_vel_m_s, float)[None, :], np.asarray(goal_acc_m_s2, float)[None, :],
            np.array([clearance_m], float)))[-1])

    def extend(self, block: Trajectory) -> NDArray[np.bool_]:
        """Account a block of rows; returns the per-row capture flags."""
        t = np.asarray(block.t_s, float).reshape(-1)
        k = t.size
        if k == 0:
            return np.zeros(0, bool)
        pos = np.asarray(block.robot_pos_m, float).reshape(k, -1)
        vel = np.asarray(block.robot_vel_m_s, float).reshape(k, -1)
        clear = np.asarray(block.clearance_m, float).reshape(-1)
        if np.any(np.isnan(clear)):
            raise ValueError("clearance must not be NaN (inf = nothing to hit)")
        pos_err = np.linalg.norm(np.asarray(block.goal_pos_m, float).reshape(k, -1) - pos,
                                 axis=1)
        vel_err = np.linalg.norm(np.asarray(block.goal_vel_m_s, float).reshape(k, -1) - vel,
                                 axis=1)
        ok = (pos_err < self.capture_radius_m) & (vel_err < self.capture_speed_m_s)
        self._collisions += int(np.count_nonzero(in_contact(clear)))
        self._min_clear = min(self._min_clear, float(np.min(clear)))
        self._capture(t, ok)
        # steps: the previous block's last row, then this block
        if self._last_pos is not None and self._last_vel is not None:
            t_all = np.concatenate([[self._last_t], t])
            p_all = np.vstack([self._last_pos, pos])
            v_all = np.vstack([self._last_vel, vel])
        else:
            t_all, p_all, v_all = t, pos, vel
        dt = np.diff(t_all)
        dv = np.diff(v_all, axis=0)
        self._path += float(np.sum(np.linalg.norm(np.diff(p_all, axis=0), axis=1)))
        good = dt > 0.0
        self._effort += float(np.sum(np.sum(dv[good] ** 2, axis=1) / dt[good]))
        self._max_speed = max(self._max_speed, float(np.max(np.linalg.norm(vel, axis=1))))
        acc_err: float | None = None
        if dt.size and dt[-1] > 0.0:
            a_rob = dv[-1] / dt[-1]
            acc_goal = np.asarray(block.goal_acc_m_s2, float).reshape(k, -1)[-1]
            acc_err = float(np.linalg.norm(acc_goal - a_rob))
        self._final = (float(pos_err[-1]), float(vel_err[-1]), acc_err)
        self.steps += k
        self._last_t = float(t[-1])
        self._last_pos, self._last_vel = pos[-1].copy(), vel[-1].copy()
        return ok

    def _capture(self, t: Array, ok: NDArray[np.bool_]) -> None:
        if not ok[-1]:
            self._captured_since = None
            return
        fails = np.flatnonzero(~ok)
        if fails.size:
            self._captured_since = float(t[fails[-1] + 1])
        elif self._captured_since is None:
            self._captured_since = float(t[0])

    def outcome(self) -> Outcome:
        """The outcome of the rows so far."""
        final = self._final or (None, None, None)
        captured = self._captured_since is not None
        return Outcome(
            steps=self.steps, duration_s=0.0 if not self.steps else self._last_t,
            collisions=self._collisions,
            min_clearance_m=self._min_clear if math.isfinite(self._min_clear) else None,
            captured=captured, time_to_capture_s=self._captured_since if captured else None,
            final_position_error_m=final[0], final_velocity_error_m_s=final[1],
            final_acceleration_error_m_s2=final[2], path_length_m=self._path,
            max_speed_m_s=self._max_speed, control_effort=self._effort)


def summarize(traj: Trajectory, capture_radius_m: float, capture_speed_m_s: float) -> Outcome:
    """The :class:`Outcome` of a whole trajectory."""
    tracker = OutcomeTracker(capture_radius_m, capture_speed_m_s)
    tracker.extend(traj)
    return tracker.outcome()


__all__ = ["CONTACT_CLEARANCE_M", "SUMMARY_KEYS", "TRAJECTORY_BASE_COLUMNS", "ObstacleShapes",
           "Outcome", "OutcomeTracker", "Trajectory", "clearance_rows", "in_contact",
           "min_clearance", "polygon_signed_distance", "summarize", "trajectory_columns"]
