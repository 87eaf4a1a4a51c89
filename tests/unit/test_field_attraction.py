"""Yin 2009 attraction, eqs. (8), (15)-(18): hand-derived values and degenerate states."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.field import (
    DEFAULT_REG_RADIUS,
    AttractionParams,
    attraction,
    attraction_potential,
)

pytestmark = pytest.mark.unit

Z2 = np.zeros(2)
Z3 = np.zeros(3)


def test_hand_derived_2d_exponents_other_than_two() -> None:
    # i = 1.5, j = 2.5, k = 3; alpha_q = 2, alpha_v = 4, alpha_a = 3.
    # q - q_g = (-3, -4): r = 5, e_qrg = (0.6, 0.8);
    #   (16) F_q = 2 * 1.5 * 5**0.5 * (0.6, 0.8) = (1.8 sqrt5, 2.4 sqrt5)
    # v - v_g = (1, 0): (17) F_v = 4 * 2.5 * 1**1.5 * (-1, 0) = (-10, 0)
    # a - a_g = (0, 2): (18) F_a = 3 * 3 * 2**2 * (0, -1) = (0, -36)
    p = AttractionParams(alpha_q=2.0, alpha_v=4.0, alpha_a=3.0, i=1.5, j=2.5, k=3.0)
    t = attraction(Z2, [1.0, 0.0], [0.0, 2.0], [3.0, 4.0], Z2, Z2, p)
    s5 = math.sqrt(5.0)
    np.testing.assert_allclose(t.f_q, [1.8 * s5, 2.4 * s5], rtol=1e-14)
    np.testing.assert_allclose(t.f_v, [-10.0, 0.0], rtol=1e-14)
    np.testing.assert_allclose(t.f_a, [0.0, -36.0], rtol=1e-14)
    np.testing.assert_allclose(t.total, [1.8 * s5 - 10.0, 2.4 * s5 - 36.0], rtol=1e-14)
    # (8) U = 2 * 5**1.5 + 4 * 1**2.5 + 3 * 2**3 = 10 sqrt5 + 4 + 24
    u = attraction_potential(Z2, [1.0, 0.0], [0.0, 2.0], [3.0, 4.0], Z2, Z2, p)
    assert u == pytest.approx(10.0 * s5 + 28.0, rel=1e-14)


def test_hand_derived_3d_quadratic_is_linear_spring() -> None:
    # i = j = k = 2 gives (34): F = 2 alpha_q (q_g - q) + 2 alpha_v (v_g - v) + 2 alpha_a (a_g - a)
    # q - q_g = (1, 2, 2), alpha_q = 0.5: F_q = -(1, 2, 2)
    # v - v_g = (0, -1, 0), alpha_v = 4: F_v = (0, 8, 0)
    # a - a_g = (0, 0, 1), alpha_a = 3: F_a = (0, 0, -6)
    p = AttractionParams(alpha_q=0.5, alpha_v=4.0, alpha_a=3.0, i=2.0, j=2.0, k=2.0)
    t = attraction([1.0, 2.0, 2.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], Z3, Z3, Z3, p)
    np.testing.assert_allclose(t.f_q, [-1.0, -2.0, -2.0], rtol=1e-14)
    np.testing.assert_allclose(t.f_v, [0.0, 8.0, 0.0], rtol=1e-14)
    np.testing.assert_allclose(t.f_a, [0.0, 0.0, -6.0], rtol=1e-14)
    np.testing.assert_allclose(t.total, [-1.0, 6.0, -8.0], rtol=1e-14)


def test_reduces_to_khatib_quadratic() -> None:
    # (9): alpha_q = xi/2, i = 2 is the classical (2) F = -xi (q - q_g); here xi = 3.
    p = AttractionParams(alpha_q=1.5, alpha_v=1.0, alpha_a=1.0, i=2.0, j=2.0, k=2.0)
    t = attraction([4.0, -1.0], Z2, Z2, [1.0, 1.0], Z2, Z2, p)
    np.testing.assert_allclose(t.total, [-9.0, 6.0], rtol=1e-14)


@pytest.mark.parametrize("ndim", [2, 3])
def test_robot_on_goal_with_goal_motion_gives_zero(ndim: int) -> None:
    # Soft landing: every relative vector zero -> every term exactly zero, U = 0.
    for exps in [(2.0, 2.0, 2.0), (0.5, 1.0, 1.5), (1.0, 0.3, 3.0)]:
        p = AttractionParams(1.0, 2.0, 3.0, *exps)
        q = np.arange(ndim, dtype=float) + 1.0
        t = attraction(q, -q, 2 * q, q, -q, 2 * q, p)
        for f in (t.f_q, t.f_v, t.f_a, t.total):
            assert np.array_equal(f, np.zeros(ndim))
        assert attraction_potential(q, -q, 2 * q, q, -q, 2 * q, p) == 0.0


def test_only_position_matches_gives_velocity_and_acceleration_terms() -> None:
    # Hard landing state: q = q_g but v != v_g: F_q = 0, F_v acts.
    p = AttractionParams(1.0, 2.0, 3.0, 2.0, 2.0, 2.0)
    t = attraction([5.0, 5.0], [1.0, 0.0], Z2, [5.0, 5.0], Z2, [0.0, 1.0], p)
    assert np.array_equal(t.f_q, Z2)
    np.testing.assert_allclose(t.f_v, [-4.0, 0.0])
    np.testing.assert_allclose(t.f_a, [0.0, 6.0])


@pytest.mark.parametrize("exponent", [1.0, 0.5])
def test_exponent_at_most_one_is_zero_at_zero_and_bounded_near_it(exponent: float) -> None:
    # The paper's remark: U is not differentiable at q = q_g for i <= 1. Chosen: F = 0 at
    # exactly zero, a linear ramp inside the regularisation radius, the true value outside.
    alpha = 2.0
    p = AttractionParams(alpha, 1.0, 1.0, exponent, 2.0, 2.0)
    reg = DEFAULT_REG_RADIUS
    at_reg = alpha * exponent * reg ** (exponent - 1.0)
    for r, expected in [(0.0, 0.0), (reg / 4, at_reg / 4), (reg, at_reg),
                        (4.0, alpha * exponent * 4.0 ** (exponent - 1.0))]:
        t = attraction([r, 0.0], Z2, Z2, Z2, Z2, Z2, p)
        np.testing.assert_allclose(t.f_q, [-expected, 0.0], rtol=1e-12, atol=0.0)
    # The ramp is continuous at the regularisation radius (within floating rounding).
    below = attraction([reg * (1 - 1e-9), 0.0], Z2, Z2, Z2, Z2, Z2, p).f_q[0]
    above = attraction([reg * (1 + 1e-9), 0.0], Z2, Z2, Z2, Z2, Z2, p).f_q[0]
    assert below == pytest.approx(above, rel=1e-6)


def test_exponent_between_one_and_two_tends_to_zero() -> None:
    # i = 1.5: |F_q| = alpha i r^0.5 -> 0 as r -> 0, no regularisation needed.
    p = AttractionParams(1.0, 1.0, 1.0, 1.5, 2.0, 2.0)
    t = attraction([1e-10, 0.0], Z2, Z2, Z2, Z2, Z2, p)
    assert np.linalg.norm(t.f_q) == pytest.approx(1.5 * 1e-5, rel=1e-12)


def test_magnitude_is_capped() -> None:
    p = AttractionParams(1.0, 1.0, 1.0, 3.0, 2.0, 2.0, max_force=100.0)
    t = attraction([1e6, 0.0], Z2, Z2, Z2, Z2, Z2, p)
    np.testing.assert_allclose(t.f_q, [-100.0, 0.0])


@pytest.mark.parametrize(
    ("field", "value"),
    [("alpha_q", 0.0), ("alpha_v", -1.0), ("alpha_a", math.nan), ("i", 0.0), ("j", math.inf),
     ("k", -2.0), ("reg_radius", 0.0), ("max_force", 0.0)],
)
def test_params_reject_bad_values_naming_the_field(field: str, value: float) -> None:
    kw = dict(alpha_q=1.0, alpha_v=1.0, alpha_a=1.0, i=2.0, j=2.0, k=2.0)
    kw[field] = value
    with pytest.raises(ValueError, match=field):
        AttractionParams(**kw)


def test_rejects_wrong_shapes_and_non_finite_input() -> None:
    p = AttractionParams(1.0, 1.0, 1.0, 2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="v_g"):
        attraction(Z2, Z2, Z2, Z2, Z3, Z2, p)
    with pytest.raises(ValueError, match="q must be finite"):
        attraction([math.nan, 0.0], Z2, Z2, Z2, Z2, Z2, p)


def test_extreme_finite_inputs_stay_finite_and_keep_direction() -> None:
    p = AttractionParams(1.0, 1.0, 1.0, 3.0, 0.5, 2.0)
    big = np.array([1e308, -1e308])
    t = attraction(big, -big, Z2, -big, big, [5e-324, 0.0], p)
    assert np.all(np.isfinite(t.total))
    # f_q along q_g - q = (-2e308, 2e308) (clipped), capped at max_force
    np.testing.assert_allclose(t.f_q, 1e9 * np.array([-1.0, 1.0]) / math.sqrt(2.0))
    # a subnormal relative acceleration still gives a (tiny) force toward a_g
    assert t.f_a[0] > 0.0 and t.f_a[1] == 0.0
