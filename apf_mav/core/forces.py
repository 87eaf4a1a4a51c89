"""The force models: one small interface, one implementation per potential field.

The planner asks its :class:`ForceModel` for the tick's force; the model is chosen once,
from ``[planner] model``, by :func:`build_force_model`, and holds its own parameters (built
once from its config section). The three:

- :class:`Yin2009`: the acceleration-aware field of Yin, Yin & Lin 2009 (``apf_mav.core.field``,
  ``apf_mav.core.repulsion``); the robot acceleration it sees is the previous command
  (``explicit``, eq. 5) or the solution of ``m a = F(a)`` (``implicit``,
  ``apf_mav.core.implicit``);
- :class:`GeCui2002` and :class:`Khatib1986`: the baselines (``apf_mav.core.baselines``),
  which do not depend on the robot acceleration.

Every model adds, when configured, the goal's acceleration fed forward through the mass,
``F_ff = m a_g`` (``[planner.scheme] goal_accel_feedforward``: the attraction then needs
no position error to accelerate the robot with the goal), and scales its repulsion by the
goal factor of :mod:`apf_mav.core.goal_scaling` (``[planner.goal_scaling]``, measured to
``FieldInput.final_goal``).

Inputs are trusted: the planner checked them (``apf_mav.core.types.checked_inputs``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from apf_mav.core import implicit
from apf_mav.core.baselines import (
    ge_cui_attraction_unchecked,
    ge_cui_repulsion_unchecked,
    khatib_attraction_unchecked,
    khatib_repulsion_unchecked,
)
from apf_mav.core.field import attraction_unchecked
from apf_mav.core.goal_scaling import GoalFactor, goal_factor, scale_ge_cui, scale_khatib
from apf_mav.core.implicit import YinField
from apf_mav.core.params import (
    GeCui2002Config,
    Khatib1986Config,
    PlannerConfig,
    SchemeConfig,
    Yin2009Config,
)
from apf_mav.core.reach_config import GoalScalingConfig
from apf_mav.core.repulsion import prepare_repulsion
from apf_mav.core.types import TargetState

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FieldInput:
    """What a field sees in one tick (trusted, checked arrays; m obstacles, n axes).

    ``q``, ``v`` (n,): robot position (m) and velocity (m/s); ``goal``: the attraction's
    target (the goal, or the section 2.4 detour point, or a subgoal); ``points`` (m, n):
    each obstacle's closest boundary point (m); ``obs_vel``, ``obs_acc`` (m, n): its
    velocity and acceleration; ``inside`` (m,): the robot centre is inside that obstacle;
    ``final_goal``: the goal itself, whose distance scales the repulsion
    (``[planner.goal_scaling]``; None: ``goal``).
    """

    q: Array
    v: Array
    goal: TargetState
    points: Array
    obs_vel: Array
    obs_acc: Array
    inside: NDArray[np.bool_]
    final_goal: TargetState | None = None

    def goal_factor(self, cfg: GoalScalingConfig) -> GoalFactor | None:
        """The goal factor of :mod:`apf_mav.core.goal_scaling`, None when it is off or
        no obstacle is given."""
        if not cfg.enabled or self.points.shape[0] == 0:
            return None
        g = self.final_goal if self.final_goal is not None else self.goal
        return goal_factor(self.q, self.v, g.pos_m, g.vel_m_s, cfg)


@dataclass(frozen=True, slots=True)
class FieldForce:
    """A model's answer: the robot acceleration the field used (m/s^2), the total
    virtual force (eq. 7, N), which obstacles repulse, whether an implicit solve
    converged."""

    robot_acc_m_s2: Array
    force_n: Array
    active: NDArray[np.bool_]
    converged: bool


class ForceModel(Protocol):
    """One potential field: its influence range and the force of a tick."""

    @property
    def influence_range_m(self) -> float:
        """rho_0, surface to surface (m): the local-minimum monitor's trap range."""
        ...

    def force(self, x: FieldInput, a_prev: Array) -> FieldForce:
        """The force at ``x``; ``a_prev`` (n,) is the previous tick's commanded
        acceleration (eq. 5's ``F_last / m`` and the implicit solve's warm start)."""
        ...


class Yin2009:
    """Yin, Yin & Lin 2009: attraction (15)-(18), repulsion (19)-(33), scheme per config."""

    def __init__(self, cfg: Yin2009Config, mass: float, robot_radius_m: float,
                 scheme: SchemeConfig,
                 goal_scaling: GoalScalingConfig | None = None) -> None:
        self._att = cfg.attraction()
        self._rep = cfg.repulsion()
        self._mass = mass
        self._r_rob = robot_radius_m
        self._scheme = scheme
        self._scaling = goal_scaling or GoalScalingConfig()
        self._ff = mass if scheme.goal_accel_feedforward else 0.0
        self.influence_range_m = cfg.rho_0

    def field_at(self, x: FieldInput) -> YinField:
        """The field of this tick as a function of the robot acceleration."""
        g = x.goal
        # (16) + (17): the attraction's a-independent terms, once (at a = a_g (18) is 0)
        att = attraction_unchecked(x.q, x.v, g.acc_m_s2, g.pos_m, g.vel_m_s, g.acc_m_s2,
                                   self._att)
        rep = None
        if x.points.shape[0]:
            rep = prepare_repulsion(x.q, x.v, x.points, x.obs_vel, x.obs_acc, self._r_rob,
                                    self._rep, x.inside)
        f_qv = att.f_q + att.f_v
        if self._ff:
            f_qv = f_qv + self._ff * g.acc_m_s2          # F_ff = m a_g
        return YinField(self._att, g.acc_m_s2, f_qv, rep, x.goal_factor(self._scaling))

    def force(self, x: FieldInput, a_prev: Array) -> FieldForce:
        fld = self.field_at(x)
        if self._scheme.acceleration == "explicit":
            a = a_prev.copy()  # (5) a = F_last / m
            return FieldForce(a, fld.force(a), fld.active, True)
        a, f, converged = implicit.solve(fld, a_prev, self._mass, self._scheme)
        return FieldForce(a, f, fld.active, converged)


class GeCui2002:
    """Ge & Cui 2002: velocity potential (10) and braking-distance repulsion."""

    def __init__(self, cfg: GeCui2002Config, robot_radius_m: float, mass: float = 1.0,
                 feedforward: bool = False,
                 goal_scaling: GoalScalingConfig | None = None) -> None:
        self._p = cfg.params()
        self._r_rob = robot_radius_m
        self._ff = mass if feedforward else 0.0
        self._scaling = goal_scaling or GoalScalingConfig()
        self.influence_range_m = cfg.rho_0

    def force(self, x: FieldInput, a_prev: Array) -> FieldForce:
        g = x.goal
        f = ge_cui_attraction_unchecked(x.q, x.v, g.pos_m, g.vel_m_s, self._p).total
        if self._ff:
            f = f + self._ff * g.acc_m_s2                 # F_ff = m a_g
        active = np.zeros(x.points.shape[0], bool)
        if x.points.shape[0]:
            rep = ge_cui_repulsion_unchecked(x.q, x.v, x.points, x.obs_vel, self._r_rob,
                                             self._p, x.inside)
            gf = x.goal_factor(self._scaling)
            f, active = f + (rep.total if gf is None else scale_ge_cui(rep, self._p, gf)), \
                rep.active
        return FieldForce(a_prev.copy(), f, active, True)


class Khatib1986:
    """Khatib 1986: eqs. (1)-(4)."""

    def __init__(self, cfg: Khatib1986Config, robot_radius_m: float, mass: float = 1.0,
                 feedforward: bool = False,
                 goal_scaling: GoalScalingConfig | None = None) -> None:
        self._p = cfg.params()
        self._r_rob = robot_radius_m
        self._ff = mass if feedforward else 0.0
        self._scaling = goal_scaling or GoalScalingConfig()
        self.influence_range_m = cfg.rho_0

    def force(self, x: FieldInput, a_prev: Array) -> FieldForce:
        f = khatib_attraction_unchecked(x.q, x.goal.pos_m, self._p)
        if self._ff:
            f = f + self._ff * x.goal.acc_m_s2            # F_ff = m a_g
        active = np.zeros(x.points.shape[0], bool)
        if x.points.shape[0]:
            rep = khatib_repulsion_unchecked(x.q, x.points, self._r_rob, self._p, x.inside)
            gf = x.goal_factor(self._scaling)
            f, active = f + (rep.total if gf is None else scale_khatib(rep, self._p, gf)), \
                rep.active
        return FieldForce(a_prev.copy(), f, active, True)


def build_force_model(config: PlannerConfig) -> ForceModel:
    """The force model of ``config.model``, built from its section (by the section's type)."""
    r_rob, mass = config.vehicle.robot_radius_m, config.vehicle.mass
    ff, scaling = config.scheme.goal_accel_feedforward, config.goal_scaling
    section = config.model_section
    if isinstance(section, GeCui2002Config):
        return GeCui2002(section, r_rob, mass, ff, scaling)
    if isinstance(section, Khatib1986Config):
        return Khatib1986(section, r_rob, mass, ff, scaling)
    return Yin2009(section, mass, r_rob, config.scheme, scaling)
