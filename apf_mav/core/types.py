"""What crosses the planner's boundary: states in, one step out, with units in the names.

Frozen, slotted dataclasses over numpy arrays (local NED metres; 2-D work uses the first
two axes, north and east). The arrays are not copied or checked when built: the planner's
public :meth:`~apf_mav.core.planner.Planner.step` checks them once with
:func:`checked_inputs` (shapes, finiteness); everything behind it trusts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Obstacles",
    "PlanStep",
    "PlannerError",
    "RobotState",
    "TargetState",
    "checked_inputs",
]


class PlannerError(ValueError):
    """An input the planner cannot use (non-finite, wrong shape); the caller brakes."""


@dataclass(frozen=True, slots=True)
class RobotState:
    """The robot's position ``pos_m`` (m) and velocity ``vel_m_s`` (m/s), shape (n,)."""

    pos_m: np.ndarray
    vel_m_s: np.ndarray


@dataclass(frozen=True, slots=True)
class TargetState:
    """The goal's position ``pos_m`` (m), velocity ``vel_m_s`` (m/s) and acceleration
    ``acc_m_s2`` (m/s^2), shape (n,)."""

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray


@dataclass(frozen=True, slots=True)
class Obstacles:
    """Obstacles' reference points and shapes, vectorised over m obstacles.

    ``pos_m``, ``vel_m_s``, ``acc_m_s2``: (m, n) metres, m/s, m/s^2 of the reference point
    (the centre of a sphere, the origin of a polygon's vertices); ``radius_m``: (m,) sphere
    radius (0 = a point; ignored where a polygon is given); ``polygons``: ``None`` or a
    tuple of m entries, each ``None`` (a sphere) or a (v, 2) array of convex vertices in
    x-y relative to ``pos_m`` (a vertical prism in 3-D); ``ids``: optional names;
    ``cooperative``: ``None`` (none is) or (m,) bool, the obstacles that are vehicles
    running this planner's safety filter with the same limits (the fleet's states): the
    filter shares the avoidance with them (docs/safety.md, 3.8).
    """

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    radius_m: np.ndarray
    polygons: tuple[np.ndarray | None, ...] | None = None
    ids: tuple[str, ...] = ()
    cooperative: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int) -> Obstacles:
        z = np.zeros((0, n))
        return cls(z, z.copy(), z.copy(), np.zeros(0))

    def __len__(self) -> int:
        return int(np.shape(self.radius_m)[0])


@dataclass(frozen=True, slots=True)
class PlanStep:
    """One tick's output. Always finite; ``|vel_cmd| <= max_speed``, ``|acc_cmd| <= max_accel``.

    ``vel_cmd_m_s`` (n,): velocity setpoint for the next interval; ``acc_cmd_m_s2`` (n,):
    its acceleration feed-forward; ``force_n`` (n,): the total virtual force (eq. 7) behind
    them; ``robot_acc_m_s2`` (n,): the robot acceleration the field used (eq. 5 or the
    implicit solution); ``repulsing``: obstacles whose repulsion is active;
    ``min_clearance_m``: smallest surface-to-surface distance robot-obstacle (``inf``
    without obstacles, negative when overlapping); ``mode``: 'field', 'waiting' or
    'escape' (section 2.4), or 'subgoal' (``[planner.subgoal]``); ``converged``: False
    when the implicit solve did not converge
    (the best iterate is used; explicit steps are always True); ``active`` (m,) bool:
    which obstacles repulse (same order as the input obstacles); ``safety``: the safety
    filter's report (None while no filter is configured); ``clearance_m`` (m,): each
    obstacle's signed surface clearance (same order; its minimum is ``min_clearance_m``).
    """

    vel_cmd_m_s: np.ndarray
    acc_cmd_m_s2: np.ndarray
    force_n: np.ndarray
    robot_acc_m_s2: np.ndarray
    repulsing: int
    min_clearance_m: float
    mode: str
    converged: bool
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    safety: Any = None
    clearance_m: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _vec(name: str, value: object, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise PlannerError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlannerError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _rows(name: str, value: object, m: int, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0 and m == 0:
        arr = arr.reshape(0, n)
    if arr.shape != (m, n):
        raise PlannerError(f"{name} must have shape ({m}, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlannerError(f"{name} must be finite")
    return arr


def checked_obstacles(obs: Obstacles, n: int) -> Obstacles:
    """``obs`` with float arrays of the right shapes, or :class:`PlannerError` naming the
    field. Polygons need at least 3 finite (x, y) vertices (convexity is checked where the
    shape enters: the scenario loader and the track codec)."""
    radius = np.asarray(obs.radius_m, dtype=np.float64).reshape(-1)
    m = radius.shape[0]
    pos = _rows("obstacles.pos_m", obs.pos_m, m, n)
    vel = _rows("obstacles.vel_m_s", obs.vel_m_s, m, n)
    acc = _rows("obstacles.acc_m_s2", obs.acc_m_s2, m, n)
    if not np.all(np.isfinite(radius)) or np.any(radius < 0.0):
        raise PlannerError(f"obstacles.radius_m must be finite and >= 0, got {radius.tolist()}")
    polygons = obs.polygons
    if polygons is not None:
        if len(polygons) != m:
            raise PlannerError(f"obstacles.polygons must have {m} entries, got {len(polygons)}")
        checked: list[np.ndarray | None] = []
        for idx, verts in enumerate(polygons):
            if verts is None:
                checked.append(None)
                continue
            arr = np.asarray(verts, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3 or not np.all(
                    np.isfinite(arr)):
                raise PlannerError(f"obstacles.polygons[{idx}] must be a finite (v >= 3, 2) "
                                   f"array, got shape {arr.shape}")
            checked.append(arr)
        polygons = tuple(checked)
    coop = obs.cooperative
    if coop is not None:
        coop = np.asarray(coop)
        if coop.shape != (m,) or coop.dtype != np.bool_:
            raise PlannerError(f"obstacles.cooperative must be a ({m},) bool array, got "
                               f"shape {coop.shape} dtype {coop.dtype}")
    return Obstacles(pos, vel, acc, radius, polygons, tuple(obs.ids), coop)


def checked_inputs(robot: RobotState, goal: TargetState, obstacles: Obstacles, t_s: float,
                   dt_s: float, n: int) -> tuple[RobotState, TargetState, Obstacles]:
    """The planner's inputs as float arrays of shape (n,) / (m, n), all finite, and
    ``t_s`` finite, ``dt_s`` finite and > 0; :class:`PlannerError` naming the first bad
    one otherwise. The one check on the way in (``Planner.step``)."""
    if not (math.isfinite(t_s) and math.isfinite(dt_s) and dt_s > 0.0):
        raise PlannerError(f"t_s and dt_s must be finite and dt_s > 0, got t_s={t_s}, "
                           f"dt_s={dt_s}")
    rs = RobotState(_vec("robot.pos_m", robot.pos_m, n), _vec("robot.vel_m_s", robot.vel_m_s, n))
    gs = TargetState(_vec("goal.pos_m", goal.pos_m, n), _vec("goal.vel_m_s", goal.vel_m_s, n),
                     _vec("goal.acc_m_s2", goal.acc_m_s2, n))
    return rs, gs, checked_obstacles(obstacles, n)
