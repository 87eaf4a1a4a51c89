"""Closed loop: a double integrator under the filter among adversarial obstacles.

The nominal controller is a saturated PD to a goal behind the obstacles; the filter's
output is applied (zero-order hold, or delayed by the latency). Chasers accelerate
straight at the robot at A_o (the worst case of the filter's assumption) up to a speed
below the robot's limit. Reported (``pytest -s``): runs, smallest surface-to-surface
separation, infeasible ticks.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import pytest

from apf_mav.core.geometry import obstacle_boundary
from apf_mav.core.safety import SafetyConfig, SafetyFilter

pytestmark = pytest.mark.unit

A_MAX, V_MAX, R_ROB, R_OBS = 3.0, 3.0, 0.5, 0.5


@dataclass
class Outcome:
    min_gap_m: float
    infeasible_ticks: int


def nominal(p: np.ndarray, v: np.ndarray, goal: np.ndarray, dt: float) -> np.ndarray:
    """PD to the goal, within the limits (as the planner's command is)."""
    u = 2.0 * (goal - p) - 2.5 * v
    u = u * min(1.0, A_MAX / max(float(np.linalg.norm(u)), 1e-12))
    w = v + u * dt
    w = w * min(1.0, V_MAX / max(float(np.linalg.norm(w)), 1e-12))
    return np.asarray((w - v) / dt)


def run(ndim: int, seed: int, chasers: int, *, latency_s: float = 0.0,
        delay_s: float = 0.0, dt: float = 0.05, steps: int = 300,
        reversing: bool = False) -> Outcome:
    rng = np.random.default_rng(seed)
    cfg = SafetyConfig(latency_s=latency_s, margin_m=0.1)
    a_o = cfg.obstacle_accel_bound_m_s2
    filt = SafetyFilter(cfg, ndim, V_MAX, A_MAX, R_ROB)
    p, v = np.zeros(ndim), np.zeros(ndim)
    goal = rng.normal(size=ndim)
    goal *= 10.0 / np.linalg.norm(goal)
    # chasers start 3-8 m away, within 60 degrees of the way to the goal
    dirs = goal / 10.0 + 0.6 * rng.normal(size=(chasers, ndim))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    op = dirs * rng.uniform(3.0, 8.0, (chasers, 1))
    ov = np.zeros((chasers, ndim))
    if reversing:  # back and forth across the path at 2 m/s, reversing instantly
        ov = rng.normal(size=(chasers, ndim))
        ov *= 2.0 / np.linalg.norm(ov, axis=1, keepdims=True)
    pipe = deque([np.zeros(ndim)] * round(delay_s / dt))
    radii = np.full(chasers, R_OBS)
    gaps = []
    for k in range(steps):
        b = obstacle_boundary(p, op, radii, None, R_ROB)
        gaps.append(float(b.clearance_m.min()))
        rep = filt.filter(p, v, nominal(p, v, goal, dt), dt, b.clearance_m, b.normals, ov)
        pipe.append(rep.acc_m_s2)
        u = pipe.popleft()
        p, v = p + v * dt + 0.5 * u * dt * dt, v + u * dt
        if reversing:
            if k % 40 == 39:
                ov = -ov
            op = op + ov * dt
            continue
        toward = p - op
        ao = a_o * toward / np.linalg.norm(toward, axis=1, keepdims=True)
        op, ov = op + ov * dt + 0.5 * ao * dt * dt, ov + ao * dt
        speed = np.linalg.norm(ov, axis=1, keepdims=True)
        ov = np.where(speed > 0.8 * V_MAX, ov * (0.8 * V_MAX) / np.maximum(speed, 1e-12), ov)
    return Outcome(min(gaps), filt.infeasible_ticks)


@pytest.mark.parametrize("ndim", [2, 3])
def test_one_chaser_never_collides(ndim: int) -> None:
    outcomes = [run(ndim, seed, 1) for seed in range(30)]
    gap = min(o.min_gap_m for o in outcomes)
    print(f"\n{ndim}-D, 1 chaser, 30 runs: min separation {gap:.3f} m, "
          f"infeasible ticks {sum(o.infeasible_ticks for o in outcomes)}")
    assert gap >= 0.1 - 1e-9                       # never inside D = margin_m
    assert all(o.infeasible_ticks == 0 for o in outcomes)


@pytest.mark.parametrize("ndim", [2, 3])
def test_latency_with_a_delayed_vehicle(ndim: int) -> None:
    """The vehicle applies each command 0.1 s late; the filter is told latency_s = 0.1."""
    outcomes = [run(ndim, seed, 1, latency_s=0.1, delay_s=0.1) for seed in range(20)]
    gap = min(o.min_gap_m for o in outcomes)
    print(f"\n{ndim}-D, 1 chaser, vehicle 0.1 s late, 20 runs: min separation {gap:.3f} m")
    assert gap > 0.0


def test_several_chasers_collide_only_after_counted_infeasible_ticks() -> None:
    """Several chasers can pin the robot between them (no joint guarantee: docs/safety.md,
    section 5): the QP is then infeasible, counted, and the fallback flies. A collision
    never happens in a run whose every tick was feasible."""
    outcomes = [run(2, seed, 3) for seed in range(20)]
    gap = min(o.min_gap_m for o in outcomes)
    hit = sum(o.min_gap_m < 0.0 for o in outcomes)
    print(f"\n2-D, 3 chasers, 20 runs: min separation {gap:.3f} m, collisions {hit}, "
          f"infeasible ticks {sum(o.infeasible_ticks for o in outcomes)}")
    for o in outcomes:
        assert o.min_gap_m >= 0.1 - 1e-9 or o.infeasible_ticks > 0


def test_obstacles_reversing_instantly() -> None:
    """Outside the assumption (unbounded acceleration at the turns): the worst-case rows
    (each obstacle turned straight at the robot at its speed) still keep it clear."""
    outcomes = [run(2, seed, 3, reversing=True) for seed in range(20)]
    gap = min(o.min_gap_m for o in outcomes)
    print(f"\n2-D, 3 reversing obstacles, 20 runs: min separation {gap:.3f} m, "
          f"infeasible ticks {sum(o.infeasible_ticks for o in outcomes)}")
    assert gap > 0.0
