"""Khatib 1986 (eqs. 1-4) and Ge & Cui 2002 baselines: hand-derived values and cases."""

from __future__ import annotations

import numpy as np
import pytest

from apf_mav.core.baselines import (
    GeCuiParams,
    KhatibParams,
    ge_cui_attraction,
    ge_cui_attraction_potential,
    ge_cui_repulsion,
    ge_cui_repulsion_potential,
    khatib_attraction,
    khatib_attraction_potential,
    khatib_repulsion,
    khatib_repulsion_potential,
)

pytestmark = pytest.mark.unit

Z2 = np.zeros(2)
K = KhatibParams(xi=2.0, eta=8.0, rho_0=4.0)
G = GeCuiParams(alpha_p=1.0, alpha_v=1.0, m=2.0, n=2.0, eta=1.0, rho_0=4.0, a_max=2.0)


def test_khatib_attraction_hand_derived() -> None:
    # (2) F = -xi (q - q_g) = 2 (1, 1); (1) U = 1/2 * 2 * 2 = 2
    np.testing.assert_allclose(khatib_attraction(Z2, [1.0, 1.0], K), [2.0, 2.0], rtol=1e-14)
    assert khatib_attraction_potential(Z2, [1.0, 1.0], K) == pytest.approx(2.0, rel=1e-14)
    assert np.array_equal(khatib_attraction([1.0, 1.0], [1.0, 1.0], K), Z2)


def test_khatib_repulsion_hand_derived_surface_distance() -> None:
    # q = 0, q_obs = (3, 0), R_rob = 1: rho = 3 - 1 = 2 (measured to the robot surface).
    # (4) F = 8 (1/2 - 1/4) (1/4) e_or = 0.5 (-1, 0); (3) U = 1/2 * 8 * (1/4)^2 = 0.25
    t = khatib_repulsion(Z2, [[3.0, 0.0]], 1.0, K)
    np.testing.assert_allclose(t.f, [[-0.5, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.total, [-0.5, 0.0], rtol=1e-14)
    np.testing.assert_allclose(khatib_repulsion_potential(Z2, [[3.0, 0.0]], 1.0, K), [0.25])


def test_khatib_repulsion_out_of_range_superposition_and_touching() -> None:
    t = khatib_repulsion(Z2, [[3.0, 0.0], [0.0, 6.0], [0.0, -1.0]], 1.0, K)
    assert t.active.tolist() == [True, False, True]
    assert np.array_equal(t.f[1], Z2)
    # touching (rho = 0): clamped at min_distance_m, finite, pushing away (+y).
    assert np.all(np.isfinite(t.f)) and t.f[2, 1] > 1e6 and t.f[2, 0] == 0.0
    np.testing.assert_allclose(t.total, t.f.sum(axis=0))


def test_ge_cui_attraction_hand_derived() -> None:
    # m = n = 2: F = 2 alpha_p (q_g - q) + 2 alpha_v (v_g - v)
    t = ge_cui_attraction(Z2, [1.0, 0.0], [0.0, 3.0], [0.0, 1.0], G)
    np.testing.assert_allclose(t.f_q, [0.0, 6.0])
    np.testing.assert_allclose(t.f_v, [-2.0, 2.0])
    np.testing.assert_allclose(t.total, [-2.0, 8.0])
    assert not t.f_a.any()
    # (10) U = 1 * 9 + 1 * 2
    assert ge_cui_attraction_potential(Z2, [1.0, 0.0], [0.0, 3.0], [0.0, 1.0], G) == 11.0


def test_ge_cui_repulsion_hand_derived() -> None:
    # q = 0, q_obs = (2, 0), R = 0: rho_s = 2, e_ro = (1, 0). v = (1, 0.5), v_obs = 0:
    # v_ro = 1, v_perp = (0, 0.5). rho_m = 1 / (2 * 2) = 0.25, g = rho_s - rho_m = 1.75,
    # eta / g^2 = 16/49.
    # F_rep1 = -(16/49)(1 + 1/2) e_ro = (-24/49, 0)
    # F_rep2 = (16/49) * 1 * 0.5 / (2 * 2) n_perp = (0, 2/49)
    # -grad_q U = (16/49)(e_or + 1 * (0, 0.5) / (2 * 2)) = (-16/49, 2/49)
    # -grad_v U = (16/49)(1/2) e_or = (-8/49, 0)
    t = ge_cui_repulsion(Z2, [1.0, 0.5], [[2.0, 0.0]], [[0.0, 0.0]], 0.0, G)
    assert t.active.tolist() == [True] and t.unavoidable.tolist() == [False]
    np.testing.assert_allclose(t.braking_dist_m, [0.25])
    np.testing.assert_allclose(t.f_rep1, [[-24 / 49, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_rep2, [[0.0, 2 / 49]], rtol=1e-14)
    np.testing.assert_allclose(t.f_q, [[-16 / 49, 2 / 49]], rtol=1e-14)
    np.testing.assert_allclose(t.f_v, [[-8 / 49, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.total, [-24 / 49, 2 / 49], rtol=1e-14)
    # U = eta (1/g - 1/rho_0) = 4/7 - 1/4
    u = ge_cui_repulsion_potential(Z2, [1.0, 0.5], [[2.0, 0.0]], [[0.0, 0.0]], 0.0, G)
    np.testing.assert_allclose(u, [4 / 7 - 0.25], rtol=1e-14)


def test_ge_cui_repulsion_cases() -> None:
    q_obs = [[2.0, 0.0], [2.0, 0.0], [0.2, 0.0], [0.0, 9.0]]
    v_obs = [[3.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    # rows: receding (v_ro = -2); zero relative velocity; unavoidable (rho_s = 0.2 <
    # rho_m = 0.25); out of range (v = (1, 0) has v_ro = 0 to an obstacle along +y).
    t = ge_cui_repulsion(Z2, [1.0, 0.0], q_obs, v_obs, 0.0, G)
    assert t.active.tolist() == [False, False, True, False]
    assert t.unavoidable.tolist() == [False, False, True, False]
    np.testing.assert_allclose(t.f_rep1[2], [-G.max_force, 0.0])  # maximal braking, away
    assert not t.f_rep1[[0, 1, 3]].any() and not t.f_rep2.any()
    u = ge_cui_repulsion_potential(Z2, [1.0, 0.0], q_obs, v_obs, 0.0, G)
    assert u[0] == 0.0 and u[1] == 0.0 and u[2] == np.inf and u[3] == 0.0


def test_ge_cui_out_of_range_counts_the_braking_distance() -> None:
    # rho_s = 5 > rho_0 = 4, but closing at 3 m/s: rho_m = 9/4 so g = 2.75 < rho_0: active.
    t = ge_cui_repulsion(Z2, [3.0, 0.0], [[5.0, 0.0]], [[0.0, 0.0]], 0.0, G)
    assert t.active.tolist() == [True]
    # rho_s = 7: g = 4.75 >= rho_0: inactive.
    t = ge_cui_repulsion(Z2, [3.0, 0.0], [[7.0, 0.0]], [[0.0, 0.0]], 0.0, G)
    assert t.active.tolist() == [False]


@pytest.mark.parametrize("field", ["xi", "eta", "rho_0"])
def test_khatib_params_validation(field: str) -> None:
    kw = dict(xi=1.0, eta=1.0, rho_0=1.0)
    kw[field] = 0.0
    with pytest.raises(ValueError, match=field):
        KhatibParams(**kw)


@pytest.mark.parametrize("field", ["alpha_p", "alpha_v", "m", "n", "eta", "rho_0", "a_max"])
def test_ge_cui_params_validation(field: str) -> None:
    kw = dict(alpha_p=1.0, alpha_v=1.0, m=2.0, n=2.0, eta=1.0, rho_0=1.0, a_max=1.0)
    kw[field] = -1.0
    with pytest.raises(ValueError, match=field):
        GeCuiParams(**kw)


def test_baselines_superpose_and_honour_inside() -> None:
    rng = np.random.default_rng(2)
    q, v = rng.normal(size=3), rng.normal(size=3)
    q_obs, v_obs = q + rng.uniform(-3, 3, (8, 3)), rng.normal(size=(8, 3))
    gc = ge_cui_repulsion(q, v, q_obs, v_obs, 0.2, G)
    kh = khatib_repulsion(q, q_obs, 0.2, K)
    assert gc.active.any() and (~gc.active).any() and kh.active.any()
    np.testing.assert_allclose(
        gc.total, sum(ge_cui_repulsion(q, v, q_obs[i:i + 1], v_obs[i:i + 1], 0.2, G).total
                      for i in range(8)), rtol=1e-12)
    np.testing.assert_allclose(
        kh.total, sum(khatib_repulsion(q, q_obs[i:i + 1], 0.2, K).total for i in range(8)),
        rtol=1e-12)
    # Centre inside an obstacle whose nearest boundary point is (1, 0): the push is toward
    # that point (the way out), i.e. +x, for both baselines.
    inside = np.array([True])
    assert khatib_repulsion(Z2, [[1.0, 0.0]], 0.1, K, inside=inside).total[0] > 0.0
    t = ge_cui_repulsion(Z2, [-1.0, 0.0], [[1.0, 0.0]], [[0.0, 0.0]], 0.1, G, inside=inside)
    assert t.active.tolist() == [True] and t.total[0] > 0.0
