"""Yin 2009 repulsion, eqs. (19)-(33): hand-derived cases, superposition, degenerate states."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.field import RepulsionParams, repulsion, repulsion_potential
from apf_mav.core.geometry import closest_point_sphere

pytestmark = pytest.mark.unit

P = RepulsionParams(eta_1=12.0, eta_2=15.0, eta_3=15.0, rho_0=4.0)  # the paper's Fig. 12 gains
Z = np.zeros((1, 2))

# Hand-derived state, 2-D: robot at the origin, R_rob = 1, obstacle point (3, 0):
# rho_obs = 3, surface distance s = 2 <= rho_0 = 4, e_ro = (1, 0), e_or = (-1, 0).
# v = (2, 1), v_obs = 0: (20) v_ro = 2 > 0, (26) v_perp = (0, 1).
Q, QOBS, R_ROB, V = np.zeros(2), np.array([[3.0, 0.0]]), 1.0, np.array([2.0, 1.0])


def test_case_1_closing_and_accelerating_toward() -> None:
    # a = (1, -2): (21) a_ro = 1 > 0 -> case 1; (27) a_perp = (0, -2).
    # (31) F_q1 = 12 / 2^2 e_or = (-3, 0); F_q2 = 15 (0, 1) / 3 = (0, 5);
    #      F_q3 = 15 (0, -2) / 3 = (0, -10); (32) F_v = 15 e_or = (-15, 0);
    # (33) F_a = 15 e_or = (-15, 0). Sum (-33, -5).
    t = repulsion(Q, V, [1.0, -2.0], QOBS, Z, Z, R_ROB, P)
    assert t.case.tolist() == [1] and t.active.tolist() == [True]
    np.testing.assert_allclose(t.f_q1, [[-3.0, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_q2, [[0.0, 5.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_q3, [[0.0, -10.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_v, [[-15.0, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_a, [[-15.0, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.total, [-33.0, -5.0], rtol=1e-14)
    # (19) case 1: U = 12 (1/2 - 1/4) + 15 * 2 + 15 * 1 = 48
    u = repulsion_potential(Q, V, [1.0, -2.0], QOBS, Z, Z, R_ROB, P)
    np.testing.assert_allclose(u, [48.0], rtol=1e-14)


def test_case_2_closing_and_accelerating_away() -> None:
    # a = (-1, -2): a_ro = -1 <= 0 -> case 2: no F_q3, no F_a. Sum (-18, 5).
    t = repulsion(Q, V, [-1.0, -2.0], QOBS, Z, Z, R_ROB, P)
    assert t.case.tolist() == [2] and t.active.tolist() == [True]
    assert np.array_equal(t.f_q3, np.zeros((1, 2))) and np.array_equal(t.f_a, np.zeros((1, 2)))
    np.testing.assert_allclose(t.total, [-18.0, 5.0], rtol=1e-14)
    # U = 12 (1/2 - 1/4) + 15 * 2 = 33
    u = repulsion_potential(Q, V, [-1.0, -2.0], QOBS, Z, Z, R_ROB, P)
    np.testing.assert_allclose(u, [33.0], rtol=1e-14)


@pytest.mark.parametrize(
    ("v", "q_obs"),
    [([-2.0, 1.0], [3.0, 0.0]),     # receding: v_ro = -2
     ([0.0, 1.0], [3.0, 0.0]),      # v_ro = 0 exactly (moving across): receding rule
     ([2.0, 1.0], [5.0001, 0.0])],  # out of range: s = 4.0001 > rho_0
)
def test_case_3_inactive(v: list[float], q_obs: list[float]) -> None:
    t = repulsion(Q, v, [1.0, 0.0], [q_obs], Z, Z, R_ROB, P)
    assert t.case.tolist() == [3] and t.active.tolist() == [False]
    for f in (t.f_q1, t.f_q2, t.f_q3, t.f_v, t.f_a):
        assert np.array_equal(f, np.zeros((1, 2)))
    assert np.array_equal(t.total, np.zeros(2))
    assert repulsion_potential(Q, v, [1.0, 0.0], [q_obs], Z, Z, R_ROB, P).tolist() == [0.0]


def test_influence_boundary_is_inclusive() -> None:
    # (19): active when rho_obs - R_rob <= rho_0; exactly at rho_0 F_q1 = eta_1 / rho_0^2.
    t = repulsion(Q, V, [0.0, 0.0], [[5.0, 0.0]], Z, Z, R_ROB, P)
    assert t.case.tolist() == [2]
    np.testing.assert_allclose(t.f_q1, [[-12.0 / 16.0, 0.0]])


def test_relative_motion_uses_obstacle_velocity_and_acceleration() -> None:
    # Obstacle moving toward a robot at rest: v - v_obs = (1, 0) closes; a - a_obs = (0.5, 0).
    t = repulsion(Q, [0.0, 0.0], [0.0, 0.0], QOBS, [[-1.0, 0.0]], [[-0.5, 0.0]], R_ROB, P)
    assert t.case.tolist() == [1]
    np.testing.assert_allclose(t.v_ro, [1.0])
    np.testing.assert_allclose(t.a_ro, [0.5])
    np.testing.assert_allclose(t.total, [-3.0 - 15.0 - 15.0, 0.0])


def test_3d_hand_derived() -> None:
    # q = 0, q_obs = (0, 0, 2), R = 0.5: rho = 2, s = 1.5, e_ro = (0, 0, 1).
    # v = (1, 0, 1): v_ro = 1, v_perp = (1, 0, 0); a = 0: case 2.
    # F_q1 = 12 / 2.25 (0, 0, -1); F_q2 = 15 (1, 0, 0) / 2 = (7.5, 0, 0); F_v = (0, 0, -15).
    t = repulsion(np.zeros(3), [1.0, 0.0, 1.0], np.zeros(3), [[0.0, 0.0, 2.0]], np.zeros((1, 3)),
                  np.zeros((1, 3)), 0.5, P)
    assert t.case.tolist() == [2]
    np.testing.assert_allclose(t.total, [7.5, 0.0, -12.0 / 2.25 - 15.0], rtol=1e-14)


def test_superposition_sum_of_single_obstacle_calls() -> None:
    rng = np.random.default_rng(7)
    for ndim in (2, 3):
        q, v, a = rng.normal(size=ndim), rng.normal(size=ndim), rng.normal(size=ndim)
        m = 30
        q_obs = q + rng.uniform(-4.0, 4.0, size=(m, ndim))
        v_obs, a_obs = rng.normal(size=(m, ndim)), rng.normal(size=(m, ndim))
        together = repulsion(q, v, a, q_obs, v_obs, a_obs, 0.3, P)
        singles = [repulsion(q, v, a, q_obs[i:i + 1], v_obs[i:i + 1], a_obs[i:i + 1], 0.3, P)
                   for i in range(m)]
        assert set(together.case.tolist()) == {1, 2, 3}  # the sum mixes every case
        np.testing.assert_allclose(together.total, sum(s.total for s in singles), rtol=1e-12)
        for i, s in enumerate(singles):
            np.testing.assert_array_equal(together.f_q1[i], s.f_q1[0])
            np.testing.assert_array_equal(together.case[i], s.case[0])


def test_no_obstacles_gives_zero() -> None:
    t = repulsion(Q, V, Q, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), R_ROB, P)
    assert t.total.shape == (2,) and np.array_equal(t.total, np.zeros(2))
    assert t.case.shape == (0,)


@pytest.mark.parametrize("surface", [0.0, -0.2, 1e-9])
def test_touching_or_overlapping_is_finite_and_pushes_away(surface: float) -> None:
    # s = rho - R_rob <= 0: clamped at min_distance_m (1e-3): F_q1 = 12 / 1e-6 along e_or.
    t = repulsion(Q, V, Q, [[R_ROB + surface, 0.0]], Z, Z, R_ROB, P)
    assert np.all(np.isfinite(t.total))
    assert t.active.tolist() == [True]
    np.testing.assert_allclose(t.f_q1, [[-12.0 / 1e-6, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(t.surface_dist_m, [surface], atol=1e-15)


def test_force_cap() -> None:
    p = RepulsionParams(12.0, 15.0, 15.0, 4.0, max_force=1e3)
    t = repulsion(Q, V, Q, [[R_ROB, 0.0]], Z, Z, R_ROB, p)
    np.testing.assert_allclose(t.f_q1, [[-1e3, 0.0]])


def test_robot_centre_on_the_obstacle_point() -> None:
    # q == q_obs: direction undefined; e_ro is taken along the relative velocity (the
    # obstacle is assumed ahead), so the force brakes: F_v = -eta_2 unit(v - v_obs).
    t = repulsion(Q, [3.0, 4.0], Q, [[0.0, 0.0]], Z, Z, 0.0, P)
    assert t.active.tolist() == [True]
    np.testing.assert_allclose(t.f_v, [[-15.0 * 0.6, -15.0 * 0.8]], rtol=1e-14)
    assert np.all(np.isfinite(t.total))
    # ... and with zero relative velocity too: v_ro = 0 -> inactive (eq. 19, third case).
    t0 = repulsion(Q, [1.0, 1.0], Q, [[0.0, 0.0]], [[1.0, 1.0]], Z, 0.0, P)
    assert t0.active.tolist() == [False] and np.array_equal(t0.total, np.zeros(2))


def test_zero_relative_velocity_is_inactive_even_when_close() -> None:
    t = repulsion(Q, [2.0, 1.0], [5.0, 0.0], QOBS, [[2.0, 1.0]], Z, R_ROB, P)
    assert t.case.tolist() == [3] and np.array_equal(t.total, np.zeros(2))


def test_centre_inside_a_sphere_pushes_toward_the_way_out() -> None:
    # Sphere centre 0, radius 2; robot centre (0.5, 0) inside. Closest boundary point
    # (2, 0). With inside=True, e_ro = (q - q_obs)/rho = (-1, 0): moving deeper (v = (-1, 0))
    # closes (v_ro = 1) and the force points to +x, toward the boundary and out.
    q = np.array([0.5, 0.0])
    pts, dist = closest_point_sphere(q, np.zeros((1, 2)), np.array([2.0]))
    inside = dist < 2.0
    t = repulsion(q, [-1.0, 0.0], Q, pts, Z, Z, 0.3, P, inside=inside)
    assert t.active.tolist() == [True]
    np.testing.assert_allclose(t.surface_dist_m, [-1.5 - 0.3])
    assert t.total[0] > 0.0 and t.total[1] == 0.0


@pytest.mark.parametrize("field", ["eta_1", "eta_2", "eta_3", "rho_0", "min_distance_m"])
def test_params_reject_non_positive_naming_the_field(field: str) -> None:
    kw = dict(eta_1=1.0, eta_2=1.0, eta_3=1.0, rho_0=1.0)
    kw[field] = -1.0
    with pytest.raises(ValueError, match=field):
        RepulsionParams(**kw)


def test_rejects_bad_shapes_and_radius() -> None:
    with pytest.raises(ValueError, match="v_obs"):
        repulsion(Q, V, Q, QOBS, np.zeros((2, 2)), Z, R_ROB, P)
    with pytest.raises(ValueError, match="q_obs"):
        repulsion(Q, V, Q, np.zeros((1, 3)), Z, Z, R_ROB, P)
    with pytest.raises(ValueError, match="r_rob"):
        repulsion(Q, V, Q, QOBS, Z, Z, math.nan, P)


def test_extreme_finite_inputs_stay_finite() -> None:
    # Relative vectors that overflow a plain subtraction (1e308 - (-1e308)) are formed from
    # halves and clipped to 1e100 keeping their direction; magnitudes are capped.
    big = np.array([1e308, -1e308])
    t = repulsion(big, -big, big, [-big], [big], [-big], 1e300, P)
    assert all(np.all(np.isfinite(getattr(t, k))) for k in ("f_q1", "f_q2", "f_v", "total"))
    t = repulsion(Q, big, -big, [[5e-324, 0.0]], Z, Z, 0.0, P)
    assert np.all(np.isfinite(t.total)) and t.active.tolist() == [True]


# -- the smooth switch (switch_width_v_m_s, switch_width_a_m_s2) ----------------------------

SMOOTH = RepulsionParams(eta_1=12.0, eta_2=15.0, eta_3=15.0, rho_0=4.0,
                         switch_width_v_m_s=1.0, switch_width_a_m_s2=2.0)


def test_smooth_case_switch_hand_values_in_the_ramp() -> None:
    # the hand state with a = (1, -2): a_ro = 1 is half way up the ramp (w_a = 2), so
    # g' = 1/2 and g = 1^2 / (2 * 2) = 1/4; v_ro = 2 >= w_v: s = 1, s' = 0 (no F_sw).
    # F_q3 = (1/2)(0, -10) = (0, -5); F_a = (1/2)(-15, 0); the rest as in case 1.
    t = repulsion(Q, V, [1.0, -2.0], QOBS, Z, Z, R_ROB, SMOOTH)
    np.testing.assert_allclose(t.f_q3, [[0.0, -5.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_a, [[-7.5, 0.0]], rtol=1e-14)
    assert not t.f_sw.any()
    np.testing.assert_allclose(t.total, [-3.0 - 15.0 - 7.5, 5.0 - 5.0], rtol=1e-14)
    # U = 12 (1/2 - 1/4) + 15 * 2 + 15 * 1/4 = 36.75
    u = repulsion_potential(Q, V, [1.0, -2.0], QOBS, Z, Z, R_ROB, SMOOTH)
    np.testing.assert_allclose(u, [36.75], rtol=1e-14)


def test_smooth_on_off_switch_hand_values_in_the_ramp() -> None:
    # v = (0.5, 1): v_ro = 0.5, t = 0.5 in the ramp (w_v = 1): s = 3/4 - 1/4 = 1/2,
    # s' = 6 t (1 - t) / w_v = 3/2. a = (-1, 0): a_ro = -1, no eta_3 term.
    # B = 12 (1/2 - 1/4) + 15 * 0.5 = 10.5; F_sw = s' B (e_or + v_perp / rho)
    #   = 15.75 ((-1, 0) + (0, 1) / 3) = (-15.75, 5.25)
    # F_q1 = s (-3, 0) = (-1.5, 0); F_q2 = s 15 (0, 1) / 3 = (0, 2.5); F_v = s 15 e_or.
    t = repulsion(Q, [0.5, 1.0], [-1.0, 0.0], QOBS, Z, Z, R_ROB, SMOOTH)
    np.testing.assert_allclose(t.f_sw, [[-15.75, 5.25]], rtol=1e-14)
    np.testing.assert_allclose(t.f_q1, [[-1.5, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.f_q2, [[0.0, 2.5]], rtol=1e-14)
    np.testing.assert_allclose(t.f_v, [[-7.5, 0.0]], rtol=1e-14)
    np.testing.assert_allclose(t.total, [-1.5 - 7.5 - 15.75, 2.5 + 5.25], rtol=1e-14)
    u = repulsion_potential(Q, [0.5, 1.0], [-1.0, 0.0], QOBS, Z, Z, R_ROB, SMOOTH)
    np.testing.assert_allclose(u, [0.5 * 10.5], rtol=1e-14)


@pytest.mark.parametrize("params", [P, SMOOTH])
def test_smooth_switch_makes_the_force_continuous_across_both_switches(
        params: RepulsionParams) -> None:
    """Across a_ro = 0 the exact (30) jumps by eta_3 e_or (F_rep_a); across v_ro = 0 by
    eta_1 / s^2 e_or + eta_2 e_or (+ F_rep_q2). The smooth forms are continuous."""
    eps = 1e-9
    a_lo, a_hi = (repulsion(Q, V, [ax, 0.0], QOBS, Z, Z, R_ROB, params).total
                  for ax in (-eps, eps))
    v_lo, v_hi = (repulsion(Q, [vx, 1.0], [-1.0, 0.0], QOBS, Z, Z, R_ROB, params).total
                  for vx in (-eps, eps))
    if params is P:
        np.testing.assert_allclose(a_hi - a_lo, [-15.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(v_hi - v_lo, [-3.0 - 15.0, 5.0], atol=1e-6)
    else:
        np.testing.assert_allclose(a_hi - a_lo, [0.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(v_hi - v_lo, [0.0, 0.0], atol=1e-6)


def test_zero_widths_are_the_papers_switch_exactly() -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        q, v, a = rng.normal(size=(3, 2)) * 2
        q_obs, v_obs, a_obs = rng.normal(size=(3, 4, 2)) * 2
        t = repulsion(q, v, a, q_obs, v_obs, a_obs, 0.3, P)
        # (30) by hand from the case: case 1 all five terms, case 2 without q3 and a
        expect = np.where((t.case == 1)[:, None], t.f_q1 + t.f_q2 + t.f_q3 + t.f_v + t.f_a,
                          np.where((t.case == 2)[:, None], t.f_q1 + t.f_q2 + t.f_v, 0.0))
        np.testing.assert_array_equal(t.total, expect.sum(axis=0))
        assert not t.f_sw.any()
        assert not t.f_q3[t.case != 1].any() and not t.f_a[t.case != 1].any()
