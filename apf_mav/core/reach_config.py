"""Config sections of the reach options (issue 10): GNRON-free repulsion, subgoals.

``[planner.goal_scaling]`` (:mod:`apf_mav.core.goal_scaling`): every model's repulsion
multiplied by a factor of the robot's distance to the goal in position and velocity, so
that the goal stays the field's minimum (Ge & Cui 2000)::

    [planner.goal_scaling]
    enabled = false              # off: the models' own repulsion (the paper's)
    distance_m = 2.0             # d0: the factor is 1/2 at this goal distance
    exponent = 2.0               # n >= 1: f = d^n / (d^n + d0^n)
    velocity_time_s = 1.0        # tau: d^2 = |q - q_g|^2 + tau^2 |v - v_g|^2

The goal's acceleration feed-forward is ``[planner.scheme] goal_accel_feedforward``
(:mod:`apf_mav.core.params`); the subgoal search is ``[planner.subgoal]``
(:mod:`apf_mav.core.subgoal`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from apf_mav.core.config_base import NONNEG, POS, Section, num

#: Accepted exponents of the goal factor (n >= 1 keeps its gradient bounded at the goal).
GOAL_EXPONENT_RANGE = (1.0, 10.0)


@dataclass(frozen=True, slots=True)
class GoalScalingConfig(Section):
    """``[planner.goal_scaling]``: the repulsion scaled by the distance to the goal."""

    SECTION: ClassVar[str] = "goal_scaling"
    enabled: bool = False
    distance_m: float = num(2.0, POS)
    exponent: float = num(2.0, GOAL_EXPONENT_RANGE)
    velocity_time_s: float = num(1.0, NONNEG)


@dataclass(frozen=True, slots=True)
class SubgoalConfig(Section):
    """``[planner.subgoal]``: the bounded visibility-graph search whose path the field
    tracks (:mod:`apf_mav.core.subgoal`)."""

    SECTION: ClassVar[str] = "subgoal"
    enabled: bool = False
    rate_hz: float = num(5.0, (0.1, 1000.0))
    search_rate_hz: float = num(1.0, (0.01, 1000.0))
    clearance_m: float = num(0.5, NONNEG)
    moving_clearance_m: float = num(0.1, NONNEG)
    lookahead_m: float = num(3.0, POS)
    window_m: float = num(30.0, POS)
    max_obstacles: int = num(12, (1, 64))
    max_expansions: int = num(64, (1, 100_000))
    expansions_per_s: float = num(100.0, (1.0, 1e6))
    max_obstacle_speed_m_s: float = num(0.5, NONNEG)
    sweep_s: float = num(0.0, NONNEG)
    circle_sides: int = num(8, (4, 32))
    stall_s: float = num(6.0, POS)
    progress_m: float = num(0.5, NONNEG)
    max_stalls: int = num(2, (0, 10))
