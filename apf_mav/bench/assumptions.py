"""Whether a scenario lies inside the safety filter's assumptions, measured per scenario.

The filter (issue "Never collide", ``apf_mav.core.safety``) promises no collision only
for obstacles that

- **fast**: are slower than the robot's speed limit over the whole run (else the robot
  cannot get away: at best "passive safety");
- **accel**: accelerate by at most ``A_o < a_max`` (its barrier assumes the worst case
  ``n . a_obstacle = A_o``; an obstacle that reverses instantly, a waypoint patrol, breaks
  it);
- **pincer**: are one of two or more obstacles that chase the robot (``motion =
  "chaser"``): the filter's guarantee is for one obstacle at a time (docs/safety.md,
  section 1); several adversaries closing in from different sides can leave no command
  that keeps every barrier, and then the filter flies its fallback, without a guarantee;
- **spawn**: start inside the safe set: the filter's own barrier at the start (the
  robot at rest), ``H = phi(d + rate tau - c1 - D) + rate - c2 >= 0``
  (:func:`apf_mav.core.safety_rows.braking_barrier`: clearance beyond the margin ``D``,
  closing no faster than the robot can brake after its latency).

The bounds are the filter's own config defaults (:class:`SafetyConfig`: ``A_o``, the
margin, the control margin and the latency), read in one place,
:data:`FILTER_ASSUMPTIONS`, on the benchmark's vehicle. Each motion's speed and
acceleration bounds over the run are computed from its spec (exact for every motion kind;
a waypoint corner or stop is a velocity step: unbounded acceleration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apf_mav.bench.worlds import MAX_ACCEL_M_S2, MAX_SPEED_M_S
from apf_mav.core.safety_config import SafetyConfig
from apf_mav.core.safety_rows import braking_barrier
from apf_mav.outcome import clearance_rows
from apf_mav.scenario import (
    Chaser,
    Circle,
    ConstantAcceleration,
    PiecewiseAcceleration,
    Scenario,
    Waypoints,
)

VIOLATIONS = ("fast", "accel", "spawn", "pincer")


@dataclass(frozen=True, slots=True)
class FilterAssumptions:
    """The safety filter's bounds the benchmark labels scenarios with.

    ``obstacle_accel_bound_m_s2`` is ``A_o``; ``safety_margin_m`` is ``D`` (kept clear
    beyond the surfaces); ``control_margin`` and ``latency_s`` as in ``[planner.safety]``;
    the robot's limits are the vehicle every benchmark planner flies
    (``apf_mav.bench.params.VEHICLE``). :meth:`of` reads them from a :class:`SafetyConfig`.
    """

    obstacle_accel_bound_m_s2: float
    safety_margin_m: float
    control_margin: float
    latency_s: float
    robot_max_speed_m_s: float = MAX_SPEED_M_S
    robot_max_accel_m_s2: float = MAX_ACCEL_M_S2

    @classmethod
    def of(cls, config: SafetyConfig) -> FilterAssumptions:
        """The bounds of a filter configured by ``config``, on the benchmark's vehicle."""
        return cls(config.obstacle_accel_bound_m_s2, config.margin_m, config.control_margin,
                   config.latency_s)

    def __post_init__(self) -> None:
        if not 0.0 < self.obstacle_accel_bound_m_s2 < self.braking_accel_m_s2:
            raise ValueError("the filter needs 0 < A_o < (1 - control_margin) a_max, got "
                             f"A_o = {self.obstacle_accel_bound_m_s2}, a_max = "
                             f"{self.robot_max_accel_m_s2}")

    @property
    def braking_accel_m_s2(self) -> float:
        """``(1 - control_margin) a_max``: what the filter brakes with (``a'`` adds
        ``- A_o``)."""
        return (1.0 - self.control_margin) * self.robot_max_accel_m_s2

    def barrier(self, gap_m: float, rate_m_s: float) -> float:
        """The filter's barrier ``H`` (m/s) for a gap and an opening rate (negative:
        closing), the robot at rest."""
        return float(braking_barrier(np.array([gap_m]), np.array([rate_m_s]),
                                     np.array(self.safety_margin_m),
                                     np.array(self.obstacle_accel_bound_m_s2),
                                     self.braking_accel_m_s2, self.robot_max_accel_m_s2,
                                     self.latency_s)[0])


#: The filter's defaults: the bounds every scenario is labelled against.
FILTER_ASSUMPTIONS = FilterAssumptions.of(SafetyConfig())


@dataclass(frozen=True, slots=True)
class AssumptionCheck:
    """``holds`` when no obstacle breaks an assumption; ``violations`` the kinds broken
    (a subset of :data:`VIOLATIONS`); ``obstacles`` (id, kinds) for each offender."""

    holds: bool
    violations: tuple[str, ...]
    obstacles: tuple[tuple[str, tuple[str, ...]], ...]


def motion_bounds(spec: object, duration_s: float) -> tuple[float, float]:
    """(max speed m/s, max |acceleration| m/s^2) of a motion over ``[0, duration_s]``."""
    if isinstance(spec, Chaser):
        return spec.max_speed_m_s, spec.max_accel_m_s2
    if isinstance(spec, Circle):
        w, r = abs(spec.angular_rate_rad_s), spec.radius_m
        return r * w, r * w * w
    if isinstance(spec, ConstantAcceleration):
        v0 = np.asarray(spec.velocity or np.zeros(len(spec.position)), float)
        a = np.asarray(spec.acceleration or np.zeros(len(spec.position)), float)
        # |v0 + a t| is convex in t: its maximum is at an end of the interval
        speed = max(float(np.linalg.norm(v0)), float(np.linalg.norm(v0 + a * duration_s)))
        return speed, float(np.linalg.norm(a))
    if isinstance(spec, PiecewiseAcceleration):
        v = np.asarray(spec.velocity or np.zeros(len(spec.position)), float)
        speed, acc, t = float(np.linalg.norm(v)), 0.0, 0.0
        for seg in spec.segments:
            if t >= duration_s:
                break
            a = np.asarray(seg.acceleration, float)
            h = min(seg.duration_s, duration_s - t)
            v = v + a * h
            speed, acc, t = max(speed, float(np.linalg.norm(v))), max(acc, float(
                np.linalg.norm(a))), t + h
        return speed, acc
    if isinstance(spec, Waypoints):
        return _waypoint_bounds(spec, duration_s)
    raise TypeError(f"unknown motion {type(spec).__name__}")


def _waypoint_bounds(spec: Waypoints, duration_s: float) -> tuple[float, float]:
    pts = np.asarray(spec.waypoints, float)
    if spec.loop and len(pts) > 1:
        pts = np.vstack([pts, pts[:1]])
    seg = np.diff(pts, axis=0)
    length = np.linalg.norm(seg, axis=1)
    keep = length > 0.0
    if not np.any(keep):
        return 0.0, 0.0
    dirs, length = seg[keep] / length[keep, None], length[keep]
    travelled = spec.speed_m_s * duration_s
    ends = np.cumsum(length)
    # the velocity changes at each corner (and at the stop, or the loop's wrap-around)
    nxt = (np.vstack([dirs[1:], dirs[:1]]) if spec.loop
           else np.vstack([dirs[1:], np.zeros((1, dirs.shape[1]))]))
    jumps = np.linalg.norm(nxt - dirs, axis=1) > 1e-9
    stepped = bool(np.any(jumps & (ends <= travelled)))
    return spec.speed_m_s, math.inf if stepped else 0.0


def check_scenario(scenario: Scenario,
                   bounds: FilterAssumptions = FILTER_ASSUMPTIONS) -> AssumptionCheck:
    """Label ``scenario`` (over its own duration) against ``bounds``."""
    spec = scenario.spec
    duration = spec.duration_s
    q0 = np.asarray(spec.robot.position, float)
    v0 = np.asarray(spec.robot.velocity or np.zeros_like(q0), float)
    shapes = scenario.shapes()
    offenders: list[tuple[str, tuple[str, ...]]] = []
    if scenario.obstacles:
        p0, pv = _start_states(scenario)
        eps = 1e-3
        c0 = clearance_rows(q0, spec.robot.radius_m, p0[None], shapes)[0]
        c1 = clearance_rows(q0 + v0 * eps, spec.robot.radius_m, (p0 + pv * eps)[None],
                            shapes)[0]
        closing = -(c1 - c0) / eps
    chasers = sum(isinstance(o.motion.spec, Chaser) for o in scenario.obstacles)
    for k, obs in enumerate(scenario.obstacles):
        kinds = []
        if chasers >= 2 and isinstance(obs.motion.spec, Chaser):
            kinds.append("pincer")
        speed, acc = motion_bounds(obs.motion.spec, duration)
        if speed >= bounds.robot_max_speed_m_s:
            kinds.append("fast")
        if acc > bounds.obstacle_accel_bound_m_s2:
            kinds.append("accel")
        if (float(c0[k]) <= bounds.safety_margin_m
                or bounds.barrier(float(c0[k]), -float(closing[k])) < 0.0):
            kinds.append("spawn")
        if kinds:
            offenders.append((obs.id, tuple(kinds)))
    broken = tuple(v for v in VIOLATIONS if any(v in kinds for _, kinds in offenders))
    return AssumptionCheck(not offenders, broken, tuple(offenders))


def _start_states(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    n = scenario.ndim
    pos, vel = [], []
    for obs in scenario.obstacles:
        spec = obs.motion.spec
        if isinstance(spec, Chaser):
            pos.append(np.asarray(spec.position, float))
            vel.append(np.asarray(spec.velocity or np.zeros(n), float))
        else:
            k = obs.motion.at(0.0)
            pos.append(k.pos)
            vel.append(k.vel)
    return np.array(pos), np.array(vel)
