"""The planner step: robot, goal and obstacles in, a limited velocity setpoint out.

One :meth:`Planner.step` per moving interval ``dt_s`` (Yin et al. 2009, section 3: "the
robot moves in every moving interval according to each velocity the algorithm gives"):

1. the obstacles' closest boundary points (:mod:`apf_mav.core.geometry`); the boundary
   point moves with the obstacle's velocity and acceleration (rotation ignored,
   assumption 3);
2. with ``[planner.subgoal]`` on, a carrot on the shortest path round the obstacles
   replaces the goal while the line to it is blocked (:mod:`apf_mav.core.subgoal`,
   ``mode`` 'subgoal'); otherwise the section 2.4 monitor
   (:mod:`apf_mav.core.local_minimum`) may swap the goal for a detour point (``mode``
   'escape');
3. the force, from the configured force model (:mod:`apf_mav.core.forces`); for
   ``yin2009`` the robot acceleration ``a`` the field sees follows ``[planner.scheme]``:

   - ``explicit`` (the paper's Fig. 1): ``a = F_last / m`` (eq. 5), then ``F = F(a)``;
   - ``implicit``: ``a`` solves ``m a = F(a)`` within the tick (closed forms, Newton's
     method only where the repulsion's case changes within the solve:
     :mod:`apf_mav.core.implicit`). The explicit scheme's acceleration feedback has gain
     ``-dF/da / m`` (``2 alpha_a / m`` for ``k = 2``) and diverges when that reaches 1;
     the implicit one has no such limit;
4. the setpoint: ``acc_cmd = F / m`` limited to ``max_accel_m_s2``,
   ``vel_cmd = v + acc_cmd dt`` limited to ``max_speed_m_s``; ``acc_cmd`` is the
   feed-forward consistent with ``vel_cmd`` (``(vel_cmd - v) / dt``);
5. the safety filter (:mod:`apf_mav.core.safety`, ``[planner.safety]``), last, on that
   acceleration command: the nearest command that keeps every obstacle's and boundary's
   braking barrier; ``vel_cmd = v + acc_cmd dt`` again and its report is
   ``PlanStep.safety`` (None with ``mode = "off"``, the paper's planner alone).

The acceleration remembered for eq. (5) is the commanded (limited) one: equal to the
paper's ``F_last / m`` while the limits are not reached, and the robot's true acceleration
over the interval when they are.

Safety contract: every output is finite and within the limits. :meth:`Planner.step` checks
its inputs once (a non-finite or misshapen one raises :class:`PlannerError`, a
``ValueError``, and leaves the planner unchanged); :meth:`Planner.step_trusted` skips that
check for callers whose inputs were validated where they entered. Either way the final
command is checked for finiteness before it leaves.
"""

from __future__ import annotations

import math

import numpy as np

from apf_mav.core.forces import FieldInput, build_force_model
from apf_mav.core.geometry import Boundary, obstacle_boundary_unchecked
from apf_mav.core.local_minimum import Guidance, LocalMinimumMonitor, ObstacleView
from apf_mav.core.params import PlannerConfig
from apf_mav.core.safety import SafetyFilter
from apf_mav.core.subgoal import SUBGOAL, SubgoalPlanner
from apf_mav.core.types import (
    Obstacles,
    PlannerError,
    PlanStep,
    RobotState,
    TargetState,
    checked_inputs,
)

__all__ = [
    "Obstacles",
    "PlanStep",
    "Planner",
    "PlannerError",
    "RobotState",
    "TargetState",
]


def _clip_norm(x: np.ndarray, limit: float) -> np.ndarray:
    norm = math.sqrt(float(x.dot(x)))  # np.linalg.norm's formula for a vector
    if norm > limit:
        return x * (limit / norm)
    return x


class Planner:
    """The stateful planner: remembers the last commanded acceleration (eq. 5).

    Parameters
    ----------
    config : PlannerConfig
        Force model, its section, scheme, limits and local-minimum settings.
    ndim : int
        2 (x, y) or 3 (x, y, z), local NED metres.
    """

    def __init__(self, config: PlannerConfig, ndim: int) -> None:
        if ndim not in (2, 3):
            raise ValueError(f"ndim must be 2 or 3, got {ndim}")
        self.config = config
        self.ndim = ndim
        self._model = build_force_model(config)
        self._monitor = LocalMinimumMonitor(config.local_minimum, config.vehicle.robot_radius_m,
                                            ndim, self._model.influence_range_m)
        self._subgoal = (SubgoalPlanner(config.subgoal, config.vehicle.robot_radius_m, ndim)
                         if config.subgoal.enabled else None)
        self._acc = np.zeros(ndim)
        v = config.vehicle
        self._safety = (SafetyFilter(config.safety, ndim, v.max_speed_m_s, v.max_accel_m_s2,
                                     v.robot_radius_m)
                        if config.safety.mode == "cbf" else None)

    @property
    def influence_range_m(self) -> float:
        """rho_0 of the configured force model (surface-to-surface metres)."""
        return self._model.influence_range_m

    def reset(self) -> None:
        """Forget the remembered acceleration, the local-minimum state and the safety
        filter's counters."""
        self._acc = np.zeros(self.ndim)
        self._monitor.reset()
        if self._subgoal is not None:
            self._subgoal.reset()
        if self._safety is not None:
            self._safety.reset()

    def step(self, robot: RobotState, goal: TargetState, obstacles: Obstacles,
             t_s: float, dt_s: float) -> PlanStep:
        """Plan the next interval of length ``dt_s`` seconds at time ``t_s`` seconds.

        Raises
        ------
        PlannerError
            On a non-finite or misshapen input; the planner's state is then unchanged.
        """
        robot, goal, obstacles = checked_inputs(robot, goal, obstacles, t_s, dt_s, self.ndim)
        return self.step_trusted(robot, goal, obstacles, t_s, dt_s)

    def step_trusted(self, robot: RobotState, goal: TargetState, obstacles: Obstacles,
                     t_s: float, dt_s: float) -> PlanStep:
        """:meth:`step` without the input check, for inputs validated where they entered.

        Requires float64 arrays: ``robot`` and ``goal`` fields of shape (ndim,),
        ``obstacles`` rows of shape (m, ndim), ``radius_m`` (m,) >= 0, polygons ``None``
        or (v >= 3, 2); all finite; ``t_s`` finite, ``dt_s`` finite and > 0 (what
        :func:`apf_mav.core.types.checked_inputs` guarantees). Other inputs give undefined
        results; the output is still checked for finiteness (``PlannerError``).
        """
        q, v = robot.pos_m, robot.vel_m_s
        bnd = self._boundary(q, obstacles)
        view = ObstacleView(obstacles.pos_m, obstacles.vel_m_s, obstacles.acc_m_s2,
                            _bounding_radius(obstacles), bnd.clearance_m, obstacles.polygons)
        carrot = (None if self._subgoal is None else
                  self._subgoal.update(t_s, dt_s, q, goal, obstacles, bnd.clearance_m))
        if carrot is not None:          # the subgoal search leads; section 2.4 starts afresh
            self._monitor.reset()
            guidance = Guidance(SUBGOAL, carrot)
        else:
            guidance = self._monitor.update(t_s, q, goal, view)
        out = self._model.force(FieldInput(q, v, guidance.target, bnd.points,
                                           obstacles.vel_m_s, obstacles.acc_m_s2, bnd.inside,
                                           goal),
                                self._acc)
        c = self.config.vehicle
        acc_cmd = _clip_norm(out.force_n / c.mass, c.max_accel_m_s2)
        vel_cmd = _clip_norm(v + acc_cmd * dt_s, c.max_speed_m_s)
        acc_cmd = _clip_norm((vel_cmd - v) / dt_s, c.max_accel_m_s2)
        safety = None
        if self._safety is not None and np.isfinite(acc_cmd).all():
            # last, on the final command: the track table already grew each radius by its
            # k sigma, so no sigma here (it would count twice)
            safety = self._safety.filter_trusted(q, v, acc_cmd, dt_s, bnd.clearance_m,
                                                 bnd.normals, obstacles.vel_m_s,
                                                 obstacles.acc_m_s2, None,
                                                 obstacles.cooperative)
            acc_cmd = safety.acc_m_s2
            vel_cmd = _clip_norm(v + acc_cmd * dt_s, c.max_speed_m_s)
        if not (np.isfinite(vel_cmd).all() and np.isfinite(acc_cmd).all()
                and np.isfinite(out.force_n).all()):
            raise PlannerError("the field produced a non-finite force; inputs were "
                               f"q={q.tolist()}, v={v.tolist()}")
        self._acc = acc_cmd
        min_clear = float(np.min(bnd.clearance_m)) if len(obstacles) else math.inf
        return PlanStep(vel_cmd_m_s=vel_cmd, acc_cmd_m_s2=acc_cmd, force_n=out.force_n,
                        robot_acc_m_s2=out.robot_acc_m_s2,
                        repulsing=int(np.count_nonzero(out.active)),
                        min_clearance_m=min_clear, mode=guidance.mode,
                        converged=out.converged, active=out.active, safety=safety,
                        clearance_m=bnd.clearance_m)

    def _boundary(self, q: np.ndarray, obs: Obstacles) -> Boundary:
        """Closest boundary points, outward normals, clearances and inside flags."""
        return obstacle_boundary_unchecked(q, obs.pos_m, obs.radius_m, obs.polygons,
                                           self.config.vehicle.robot_radius_m)


def _bounding_radius(obs: Obstacles) -> np.ndarray:
    if obs.polygons is None:
        return obs.radius_m
    radius = np.array(obs.radius_m, dtype=float)
    for idx, verts in enumerate(obs.polygons):
        if verts is not None:
            radius[idx] = float(np.max(np.linalg.norm(verts, axis=1)))
    return radius
