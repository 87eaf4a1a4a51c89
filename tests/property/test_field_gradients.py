"""Every force term against a central finite-difference gradient of its potential.

``F = -grad U`` in q, v and a (eqs. (11)-(18), (30)-(33); Khatib's (2), (4); Ge & Cui's
gradient in position and velocity), at random states drawn by hypothesis, in 2-D and 3-D,
for exponents other than 2. The states are drawn inside one case of the piecewise
potentials with margins far larger than the difference step, so the finite difference
never straddles a case boundary. The potential's obstacle point ``q_obs`` is held fixed,
as in the paper's derivation.

Tolerance: central differences with step ``h = 1e-6 max(1, |x_i|)``;
``|F - F_fd| <= RTOL |F_fd| + ATOL (1 + max|F_fd|)`` with RTOL = 1e-5, ATOL = 1e-7.
"""

from __future__ import annotations

import numpy as np
import pytest
from gradcheck import assert_is_neg_grad, perpendicular, unit, vec
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
from apf_mav.core.field import (
    AttractionParams,
    RepulsionParams,
    attraction,
    attraction_potential,
    repulsion,
    repulsion_potential,
)

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
NDIMS = pytest.mark.parametrize("ndim", [2, 3])

Array = np.ndarray


def far_from_zero(x: Array, r: float = 0.05) -> Array:
    """``x`` moved so that its norm is at least ``r`` (keeps FD away from the kink at 0)."""
    n = float(np.linalg.norm(x))
    if n >= r:
        return x
    return np.eye(x.size)[0] * r if n == 0.0 else x * (r / n)


# ---------------------------------------------------------------------------------------
# Yin attraction, eqs. (16)-(18)

EXPONENTS = st.one_of(st.just((1.5, 2.5, 3.0)),
                      st.tuples(*(st.floats(0.3, 4.0) for _ in range(3))))


@NDIMS
@SETTINGS
@given(data=st.data(), exps=EXPONENTS,
       gains=st.tuples(*(st.floats(0.1, 10.0) for _ in range(3))))
def test_yin_attraction_is_neg_gradient(ndim: int, data: st.DataObject,
                                        exps: tuple[float, float, float],
                                        gains: tuple[float, float, float]) -> None:
    p = AttractionParams(*gains, *exps)
    q, v, a = (data.draw(vec(ndim)) for _ in range(3))
    q_g = q - far_from_zero(data.draw(vec(ndim)))
    v_g = v - far_from_zero(data.draw(vec(ndim)))
    a_g = a - far_from_zero(data.draw(vec(ndim)))
    t = attraction(q, v, a, q_g, v_g, a_g, p)
    # Eq. (8) is separable: each term's gradient is taken with the other two relative
    # vectors zero, so the other terms' values add no rounding noise to the difference.
    assert_is_neg_grad(t.f_q, lambda x: attraction_potential(x, v_g, a_g, q_g, v_g, a_g, p), q)
    assert_is_neg_grad(t.f_v, lambda x: attraction_potential(q_g, x, a_g, q_g, v_g, a_g, p), v)
    assert_is_neg_grad(t.f_a, lambda x: attraction_potential(q_g, v_g, x, q_g, v_g, a_g, p), a)
    np.testing.assert_allclose(t.total, t.f_q + t.f_v + t.f_a, rtol=0, atol=0)


# ---------------------------------------------------------------------------------------
# Yin repulsion, eqs. (19)-(33)


@st.composite
def yin_closing_state(draw: st.DrawFn, ndim: int, case: int) -> dict[str, object]:
    """A state inside case 1 or 2 of eq. (19), with margins."""
    p = RepulsionParams(eta_1=draw(st.floats(0.1, 20.0)), eta_2=draw(st.floats(0.1, 20.0)),
                        eta_3=draw(st.floats(0.1, 20.0)), rho_0=draw(st.floats(1.0, 6.0)))
    r_rob = draw(st.floats(0.0, 1.0))
    # the centre distance r_rob + s at least 0.25 m: the central difference's truncation
    # error grows as h^2 / rho^3 and exceeded the tolerance at rho = 0.05 m
    s = draw(st.floats(max(0.05, 0.25 - r_rob), p.rho_0 - 0.01))
    q, e = draw(vec(ndim)), draw(unit(ndim))
    q_obs = q + (r_rob + s) * e
    v_ro = draw(st.floats(0.01, 5.0))
    a_ro = draw(st.floats(0.01, 5.0)) * (1.0 if case == 1 else -1.0)
    v_obs, a_obs = draw(vec(ndim, 5.0)), draw(vec(ndim, 5.0))
    v = v_obs + v_ro * e + draw(perpendicular(e, 5.0))
    a = a_obs + a_ro * e + draw(perpendicular(e, 5.0))
    return dict(q=q, v=v, a=a, q_obs=q_obs[None], v_obs=v_obs[None], a_obs=a_obs[None],
                r_rob=r_rob, p=p)


def _u_terms(q: Array, v: Array, a: Array, st_: dict[str, object]) -> tuple[float, ...]:
    """Eq. (19)'s three terms written out from the paper (test oracle, q_obs fixed)."""
    p = st_["p"]
    assert isinstance(p, RepulsionParams)
    q_obs, v_obs, a_obs = (np.asarray(st_[k])[0] for k in ("q_obs", "v_obs", "a_obs"))
    rho = float(np.linalg.norm(q_obs - q))
    e_ro = (q_obs - q) / rho
    u1 = p.eta_1 * (1.0 / (rho - float(st_["r_rob"])) - 1.0 / p.rho_0)  # type: ignore[arg-type]
    u2 = p.eta_2 * float((v - v_obs) @ e_ro)      # eta_2 v_ro, (20)
    u3 = p.eta_3 * float((a - a_obs) @ e_ro)      # eta_3 a_ro, (21)
    return u1, u2, u3


@NDIMS
@pytest.mark.parametrize("case", [1, 2])
@SETTINGS
@given(data=st.data())
def test_yin_repulsion_terms_are_neg_gradients(ndim: int, case: int,
                                               data: st.DataObject) -> None:
    s = data.draw(yin_closing_state(ndim, case))
    q, v, a = (np.asarray(s[k]) for k in ("q", "v", "a"))
    t = repulsion(**s)  # type: ignore[arg-type]
    assert t.case.tolist() == [case]
    # (31) F_q1 = -grad_q eta_1 (1/(rho - R) - 1/rho_0)
    assert_is_neg_grad(t.f_q1[0], lambda x: _u_terms(x, v, a, s)[0], q)
    # (31) F_q2 = -grad_q eta_2 v_ro ; (32) F_v = -grad_v eta_2 v_ro
    assert_is_neg_grad(t.f_q2[0], lambda x: _u_terms(x, v, a, s)[1], q)
    assert_is_neg_grad(t.f_v[0], lambda x: _u_terms(q, x, a, s)[1], v)
    if case == 1:
        # (31) F_q3 = -grad_q eta_3 a_ro ; (33) F_a = -grad_a eta_3 a_ro
        assert_is_neg_grad(t.f_q3[0], lambda x: _u_terms(x, v, a, s)[2], q)
        assert_is_neg_grad(t.f_a[0], lambda x: _u_terms(q, v, x, s)[2], a)
    else:
        assert not t.f_q3.any() and not t.f_a.any()
    # The library's own potential (19) agrees with the total in each variable.
    rest = {k: s[k] for k in ("q_obs", "v_obs", "a_obs", "r_rob", "p")}

    def u(qq: Array, vv: Array, aa: Array) -> float:
        return float(repulsion_potential(qq, vv, aa, **rest).sum())  # type: ignore[arg-type]

    assert_is_neg_grad(t.f_q1[0] + t.f_q2[0] + t.f_q3[0], lambda x: u(x, v, a), q)
    assert_is_neg_grad(t.f_v[0], lambda x: u(q, x, a), v)
    assert_is_neg_grad(t.f_a[0], lambda x: u(q, v, x), a)


# ---------------------------------------------------------------------------------------
# Khatib 1986, eqs. (1)-(4)


@NDIMS
@SETTINGS
@given(data=st.data(), xi=st.floats(0.1, 10.0), eta=st.floats(0.1, 20.0),
       rho_0=st.floats(1.0, 6.0), r_rob=st.floats(0.0, 1.0))
def test_khatib_is_neg_gradient(ndim: int, data: st.DataObject, xi: float, eta: float,
                                rho_0: float, r_rob: float) -> None:
    p = KhatibParams(xi=xi, eta=eta, rho_0=rho_0)
    q, q_g = data.draw(vec(ndim)), data.draw(vec(ndim))
    assert_is_neg_grad(khatib_attraction(q, q_g, p),
                       lambda x: khatib_attraction_potential(x, q_g, p), q)
    s = data.draw(st.floats(0.05, rho_0 - 0.01))
    q_obs = (q + (r_rob + s) * data.draw(unit(ndim)))[None]
    t = khatib_repulsion(q, q_obs, r_rob, p)
    assert t.active.tolist() == [True]
    assert_is_neg_grad(t.f[0], lambda x: float(khatib_repulsion_potential(x, q_obs, r_rob, p)[0]),
                       q)


# ---------------------------------------------------------------------------------------
# Ge & Cui 2002


@st.composite
def ge_cui_state(draw: st.DrawFn, ndim: int) -> dict[str, object]:
    """A closing state with 0 < rho_s - rho_m < rho_0 (the defined, active branch)."""
    p = GeCuiParams(alpha_p=draw(st.floats(0.1, 10.0)), alpha_v=draw(st.floats(0.1, 10.0)),
                    m=draw(st.floats(0.3, 4.0)), n=draw(st.floats(0.3, 4.0)),
                    eta=draw(st.floats(0.1, 20.0)), rho_0=draw(st.floats(1.0, 6.0)),
                    a_max=draw(st.floats(0.5, 5.0)))
    r_rob = draw(st.floats(0.0, 1.0))
    v_ro = draw(st.floats(0.01, 4.0))
    gap = draw(st.floats(0.05, p.rho_0 - 0.05))
    rho_s = gap + v_ro * v_ro / (2.0 * p.a_max)
    q, e = draw(vec(ndim)), draw(unit(ndim))
    v_obs = draw(vec(ndim, 5.0))
    v = v_obs + v_ro * e + draw(perpendicular(e, 5.0))
    return dict(q=q, v=v, q_obs=(q + (r_rob + rho_s) * e)[None], v_obs=v_obs[None],
                r_rob=r_rob, p=p)


@NDIMS
@SETTINGS
@given(data=st.data())
def test_ge_cui_repulsion_is_neg_gradient_in_position_and_velocity(
        ndim: int, data: st.DataObject) -> None:
    s = data.draw(ge_cui_state(ndim))
    q, v = np.asarray(s["q"]), np.asarray(s["v"])
    rest = {k: s[k] for k in ("q_obs", "v_obs", "r_rob", "p")}
    t = ge_cui_repulsion(q, v, **rest)  # type: ignore[arg-type]
    assert t.active.tolist() == [True] and t.unavoidable.tolist() == [False]

    def u(qq: Array, vv: Array) -> float:
        return float(ge_cui_repulsion_potential(qq, vv, **rest)[0])  # type: ignore[arg-type]

    assert_is_neg_grad(t.f_q[0], lambda x: u(x, v), q)      # -grad_q U
    assert_is_neg_grad(t.f_v[0], lambda x: u(q, x), v)      # -grad_v U
    # Ge & Cui's printed split F_rep1 (along the line) + F_rep2 (sideways) is the same force.
    np.testing.assert_allclose(t.f_rep1[0] + t.f_rep2[0], t.f_q[0] + t.f_v[0],
                               rtol=1e-12, atol=1e-12)
    e_ro = (np.asarray(s["q_obs"])[0] - q) / np.linalg.norm(np.asarray(s["q_obs"])[0] - q)
    assert abs(float(t.f_rep2[0] @ e_ro)) <= 1e-9 * (1.0 + np.linalg.norm(t.f_rep2[0]))
    assert float(t.f_rep1[0] @ e_ro) < 0.0


@NDIMS
@SETTINGS
@given(data=st.data())
def test_ge_cui_attraction_is_neg_gradient(ndim: int, data: st.DataObject) -> None:
    s = data.draw(ge_cui_state(ndim))
    p = s["p"]
    assert isinstance(p, GeCuiParams)
    q, v = data.draw(vec(ndim)), data.draw(vec(ndim))
    q_g = q - far_from_zero(data.draw(vec(ndim)))
    v_g = v - far_from_zero(data.draw(vec(ndim)))
    t = ge_cui_attraction(q, v, q_g, v_g, p)
    assert_is_neg_grad(t.f_q, lambda x: ge_cui_attraction_potential(x, v_g, q_g, v_g, p), q)
    assert_is_neg_grad(t.f_v, lambda x: ge_cui_attraction_potential(q_g, x, q_g, v_g, p), v)
    assert not t.f_a.any()


# ---------------------------------------------------------------------------------------
# Yin repulsion with the smooth switch (widths w_v, w_a > 0)

REGIONS_V = ("ramp", "flat")
REGIONS_A = ("off", "ramp", "flat")


@st.composite
def yin_smooth_state(draw: st.DrawFn, ndim: int, v_region: str,
                     a_region: str) -> dict[str, object]:
    """A state with v_ro in the switch's ramp (0, w_v) or past it, and a_ro below 0, in
    the ramp (0, w_a) or past it, each with margins far larger than the difference step."""
    w_v, w_a = draw(st.floats(0.5, 2.0)), draw(st.floats(0.5, 2.0))
    p = RepulsionParams(eta_1=draw(st.floats(0.1, 20.0)), eta_2=draw(st.floats(0.1, 20.0)),
                        eta_3=draw(st.floats(0.1, 20.0)), rho_0=draw(st.floats(1.0, 6.0)),
                        switch_width_v_m_s=w_v, switch_width_a_m_s2=w_a)
    r_rob = draw(st.floats(0.0, 1.0))
    s = draw(st.floats(max(0.05, 0.25 - r_rob), p.rho_0 - 0.01))
    q, e = draw(vec(ndim)), draw(unit(ndim))
    q_obs = q + (r_rob + s) * e
    v_ro = w_v * (draw(st.floats(0.1, 0.9)) if v_region == "ramp" else draw(st.floats(1.1, 3.0)))
    a_ro = w_a * {"off": -draw(st.floats(0.1, 3.0)), "ramp": draw(st.floats(0.1, 0.9)),
                  "flat": draw(st.floats(1.1, 3.0))}[a_region]
    v_obs, a_obs = draw(vec(ndim, 5.0)), draw(vec(ndim, 5.0))
    v = v_obs + v_ro * e + draw(perpendicular(e, 5.0))
    a = a_obs + a_ro * e + draw(perpendicular(e, 5.0))
    return dict(q=q, v=v, a=a, q_obs=q_obs[None], v_obs=v_obs[None], a_obs=a_obs[None],
                r_rob=r_rob, p=p)


def _u_smooth(q: Array, v: Array, a: Array, st_: dict[str, object]) -> float:
    """The smoothed eq. (19) written out (test oracle, q_obs fixed):
    s(v_ro) [eta_1 (1/(rho - R) - 1/rho_0) + eta_2 v_ro + eta_3 g(a_ro)] with the C^1
    smoothstep s (3t^2 - 2t^3 on [0, w_v]) and g (a^2 / (2 w_a) on [0, w_a], then
    a - w_a / 2)."""
    p = st_["p"]
    assert isinstance(p, RepulsionParams)
    q_obs, v_obs, a_obs = (np.asarray(st_[k])[0] for k in ("q_obs", "v_obs", "a_obs"))
    rho = float(np.linalg.norm(q_obs - q))
    e_ro = (q_obs - q) / rho
    v_ro, a_ro = float((v - v_obs) @ e_ro), float((a - a_obs) @ e_ro)
    w_v, w_a = p.switch_width_v_m_s, p.switch_width_a_m_s2
    t = min(max(v_ro / w_v, 0.0), 1.0)
    s = t * t * (3.0 - 2.0 * t)
    g = 0.0 if a_ro <= 0.0 else (a_ro * a_ro / (2.0 * w_a) if a_ro < w_a else a_ro - w_a / 2)
    bracket = (p.eta_1 * (1.0 / (rho - float(st_["r_rob"])) - 1.0 / p.rho_0)  # type: ignore[arg-type]
               + p.eta_2 * v_ro + p.eta_3 * g)
    return s * bracket


@NDIMS
@pytest.mark.parametrize("v_region", REGIONS_V)
@pytest.mark.parametrize("a_region", REGIONS_A)
@SETTINGS
@given(data=st.data())
def test_smoothed_yin_repulsion_is_neg_gradient(ndim: int, v_region: str, a_region: str,
                                                data: st.DataObject) -> None:
    s = data.draw(yin_smooth_state(ndim, v_region, a_region))
    q, v, a = (np.asarray(s[k]) for k in ("q", "v", "a"))
    t = repulsion(**s)  # type: ignore[arg-type]
    assert t.active.tolist() == [True]
    # F_rep_sw = s' B (e_or + v_perp / rho): its part along e_or is -grad_v, the rest -grad_q
    e_or = (q - np.asarray(s["q_obs"])[0]) / np.linalg.norm(q - np.asarray(s["q_obs"])[0])
    sw_v = float(t.f_sw[0] @ e_or) * e_or
    sw_q = t.f_sw[0] - sw_v
    if v_region == "flat":
        assert not t.f_sw.any()
    f_q = t.f_q1[0] + t.f_q2[0] + t.f_q3[0] + sw_q
    assert_is_neg_grad(f_q, lambda x: _u_smooth(x, v, a, s), q)
    assert_is_neg_grad(t.f_v[0] + sw_v, lambda x: _u_smooth(q, x, a, s), v)
    assert_is_neg_grad(t.f_a[0], lambda x: _u_smooth(q, v, x, s), a)
    # the library's own smoothed potential agrees with the oracle
    rest = {k: s[k] for k in ("q_obs", "v_obs", "a_obs", "r_rob", "p")}
    lib = float(repulsion_potential(q, v, a, **rest).sum())  # type: ignore[arg-type]
    assert lib == pytest.approx(_u_smooth(q, v, a, s), rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(t.total, f_q + t.f_v[0] + sw_v + t.f_a[0], rtol=1e-12,
                               atol=1e-12)
