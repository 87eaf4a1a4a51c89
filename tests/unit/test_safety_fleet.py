"""Cooperative (fleet) obstacles: the pair's reciprocal row, half each, no worst case.

Closed loop: two or three double integrators, each under its own filter, each seeing the
others as cooperative obstacles (their true states), fly crossing courses; the smallest
surface-to-surface gap stays above the filter's D and nobody stalls short of its goal.
"""

from __future__ import annotations

import numpy as np
import pytest

from apf_mav.core.geometry import obstacle_boundary
from apf_mav.core.planner import PlannerError
from apf_mav.core.safety import SafetyConfig, SafetyFilter
from apf_mav.core.safety_build import RowBuilder
from apf_mav.core.safety_rows import curvature_term, thresholds
from apf_mav.core.types import Obstacles, checked_obstacles

pytestmark = pytest.mark.unit

A_MAX, V_MAX, R = 3.0, 3.0, 0.5


def test_a_cooperative_row_is_half_the_pairs_row_and_has_no_worst_case() -> None:
    cfg = SafetyConfig(latency_s=0.1, margin_m=0.2)
    brake = (1.0 - cfg.control_margin) * A_MAX
    build = RowBuilder(cfg, 2, A_MAX, brake, R)
    rng = np.random.default_rng(5)
    dt, lam = 0.1, min(1.0, cfg.gain_1_s * 0.1)
    for _ in range(50):
        k = int(rng.integers(1, 5))
        d = rng.uniform(0.3, 6.0, k)
        ang = rng.uniform(0.0, 2 * np.pi, k)
        nrm = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        v, vo = rng.uniform(-2.0, 2.0, 2), rng.uniform(-2.0, 2.0, (k, 2))
        coop = rng.random(k) < 0.5
        p = np.zeros(2)
        vec = build.rows(p, v, dt, d, nrm, vo, None, None, coop=coop)          # numpy
        flt = build.rows(p, v, dt, d, nrm, vo, None, None, screen=True, coop=coop)  # floats
        if flt.index is not None:
            continue
        for i in range(4):
            np.testing.assert_allclose(flt.stage(i), vec.stage(i), rtol=1e-10, atol=1e-10)
        rate = nrm @ v - np.einsum("ij,ij->i", nrm, vo)
        # the pair: relative control, A = 0, twice the braking and the limit; half of it
        pair = thresholds(d, rate, cfg.margin_m, 0.0, curvature_term(d, A_MAX, R, A_MAX, dt),
                          2 * brake, 2 * A_MAX, cfg.latency_s, dt, lam)
        np.testing.assert_allclose(vec.stage(0)[coop], 0.5 * pair.decay()[coop], rtol=1e-12)
        np.testing.assert_allclose(vec.stage(2)[coop], vec.stage(0)[coop])  # no worst case
        alone = build.rows(p, v, dt, d, nrm, vo, None, None)
        np.testing.assert_allclose(vec.stage(0)[~coop], alone.stage(0)[~coop])


def test_cooperative_flags_are_checked() -> None:
    z = np.zeros((2, 2))
    bad = Obstacles(z, z, z, np.ones(2), cooperative=np.array([1, 0]))
    with pytest.raises(PlannerError, match=r"obstacles\.cooperative"):
        checked_obstacles(bad, 2)
    filt = SafetyFilter(SafetyConfig(), 2, V_MAX, A_MAX, R)
    with pytest.raises(ValueError, match="cooperative"):
        filt.filter(np.zeros(2), np.zeros(2), np.zeros(2), 0.1, np.ones(2), np.eye(2), z,
                    cooperative=np.array([True]))


def fly(starts: np.ndarray, goals: np.ndarray, cooperative: bool, steps: int = 400,
        dt: float = 0.05) -> tuple[float, np.ndarray, int]:
    """Each vehicle's filter sees the others' true states; returns the smallest gap, the
    final distances to the goals and the fallback ticks."""
    n = starts.shape[0]
    cfg = SafetyConfig(latency_s=0.0, margin_m=0.1)
    filters = [SafetyFilter(cfg, 2, V_MAX, A_MAX, R) for _ in range(n)]
    p, v = starts.astype(float).copy(), np.zeros_like(starts, dtype=float)
    gaps = []
    for _ in range(steps):
        u = np.zeros_like(p)
        for i in range(n):
            others = [j for j in range(n) if j != i]
            b = obstacle_boundary(p[i], p[others], np.full(n - 1, R), None, R)
            gaps.append(float(b.clearance_m.min()))
            w = 2.0 * (goals[i] - p[i]) - 2.5 * v[i]
            w *= min(1.0, A_MAX / max(float(np.linalg.norm(w)), 1e-12))
            rep = filters[i].filter(p[i], v[i], w, dt, b.clearance_m, b.normals, v[others],
                                    cooperative=np.full(n - 1, cooperative))
            u[i] = rep.acc_m_s2
        p, v = p + v * dt + 0.5 * u * dt * dt, v + u * dt
    return min(gaps), np.linalg.norm(p - goals, axis=1), sum(f.infeasible_ticks
                                                             for f in filters)


def test_three_cooperative_vehicles_cross_apart_and_arrive() -> None:
    starts = np.array([[0.0, 10.0], [10.0, 0.0], [18.0, 2.0]])
    goals = np.array([[20.0, 10.0], [10.0, 20.0], [2.0, 18.0]])
    gap, left, fallback = fly(starts, goals, cooperative=True)
    print(f"cooperative: min gap {gap:.3f} m, left {left.round(2)}, fallback {fallback}")
    assert gap >= 0.1 - 1e-6 and fallback == 0
    assert np.all(left < 0.5)


def test_two_cooperative_vehicles_head_on_keep_apart() -> None:
    # nearly head on: the worst pair for the reciprocal row
    gap, _, fallback = fly(np.array([[0.0, 0.0], [12.0, 0.3]]),
                           np.array([[12.0, 0.0], [0.0, 0.3]]), cooperative=True)
    assert gap >= 0.1 - 1e-6 and fallback == 0
