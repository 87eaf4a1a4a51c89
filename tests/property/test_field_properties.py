"""The field's guarantees as properties (hypothesis).

- F_att's terms are zero exactly when their relative vector is zero, and U_att (eq. 8) is
  zero exactly when relative position, velocity and acceleration are all zero. (The
  *sum* F_att can also vanish elsewhere, where the three terms balance, e.g. at rest
  behind a goal moving away: the paper's claim is about U.)
- Repulsion is zero outside rho_0 and when receding (v_ro <= 0), eq. (19) case 3.
- F_rep_q1 points away from the obstacle point, along e_or; F_rep_v and F_rep_a too;
  F_rep_q2 and F_rep_q3 are perpendicular to the robot-obstacle line.
- Every output is finite for any finite input (states over the whole float range,
  parameters over their accepted ranges).

Floating-point note for the zero property: a relative vector shorter than ~1e-6 with a
large exponent can give a force that underflows to 0, so the "nonzero" side draws vectors
of norm >= 1e-6 and exponents <= 5.
"""

from __future__ import annotations

import numpy as np
import pytest
from gradcheck import unit, vec
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from apf_mav.core.baselines import (
    GeCuiParams,
    KhatibParams,
    ge_cui_attraction,
    ge_cui_repulsion,
    khatib_attraction,
    khatib_repulsion,
)
from apf_mav.core.field import (
    AttractionParams,
    RepulsionParams,
    attraction,
    attraction_potential,
    repulsion,
)

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True)
NDIMS = pytest.mark.parametrize("ndim", [2, 3])
Array = np.ndarray


@st.composite
def zero_or_not(draw: st.DrawFn, ndim: int) -> Array:
    """Exactly zero, or a vector of norm in [1e-6, 1e3]."""
    if draw(st.booleans()):
        return np.zeros(ndim)
    return draw(unit(ndim)) * draw(st.floats(1e-6, 1e3))


# ---------------------------------------------------------------------------------------
# attraction


@NDIMS
@SETTINGS
@given(data=st.data(), exps=st.tuples(*(st.floats(0.1, 5.0) for _ in range(3))),
       gains=st.tuples(*(st.floats(1e-3, 1e3) for _ in range(3))))
def test_attraction_zero_exactly_when_relative_state_zero(
        ndim: int, data: st.DataObject, exps: tuple[float, ...],
        gains: tuple[float, ...]) -> None:
    p = AttractionParams(*gains, *exps)
    q_g, v_g, a_g = (data.draw(vec(ndim, 100.0)) for _ in range(3))
    dq, dv, da = (data.draw(zero_or_not(ndim)) for _ in range(3))
    q, v, a = q_g + dq, v_g + dv, a_g + da
    t = attraction(q, v, a, q_g, v_g, a_g, p)
    for f, rel in ((t.f_q, q - q_g), (t.f_v, v - v_g), (t.f_a, a - a_g)):
        assert (not f.any()) == (not rel.any())
        if rel.any():  # along -rel: toward the goal's state
            assert float(f @ rel) < 0.0
    all_zero = not (q - q_g).any() and not (v - v_g).any() and not (a - a_g).any()
    if all_zero:
        assert not t.total.any()
    u = attraction_potential(q, v, a, q_g, v_g, a_g, p)
    assert (u == 0.0) == all_zero and u >= 0.0


# ---------------------------------------------------------------------------------------
# repulsion

REP = st.builds(RepulsionParams, eta_1=st.floats(0.1, 50.0), eta_2=st.floats(0.1, 50.0),
                eta_3=st.floats(0.1, 50.0), rho_0=st.floats(0.5, 10.0))


@st.composite
def obstacle_state(draw: st.DrawFn, ndim: int, s_lo: float, s_hi: float,
                   v_ro_lo: float, v_ro_hi: float) -> tuple[Array, ...]:
    """(q, v, a, q_obs, v_obs, a_obs, r_rob) with surface distance and v_ro in ranges."""
    r_rob = draw(st.floats(0.0, 2.0))
    # the centre stays >= 1e-3 from q_obs (q == q_obs has its own rule, tested in the units)
    s = draw(st.floats(max(s_lo, 1e-3 - r_rob), max(s_hi, 1e-3 - r_rob)))
    q, e = draw(vec(ndim)), draw(unit(ndim))
    q_obs = q + (r_rob + s) * e
    v_obs, a_obs, a = draw(vec(ndim, 5.0)), draw(vec(ndim, 5.0)), draw(vec(ndim, 5.0))
    w = draw(vec(ndim, 5.0))
    v = v_obs + draw(st.floats(v_ro_lo, v_ro_hi)) * e + (w - float(w @ e) * e)
    return q, v, a, q_obs[None], v_obs[None], a_obs[None], np.float64(r_rob)


def _all_terms_zero(t: object) -> bool:
    return not any(np.asarray(getattr(t, k)).any()
                   for k in ("f_q1", "f_q2", "f_q3", "f_v", "f_a", "total"))


@NDIMS
@SETTINGS
@given(data=st.data(), p=REP, excess=st.floats(1e-6, 100.0))
def test_repulsion_zero_outside_influence_distance(ndim: int, data: st.DataObject,
                                                   p: RepulsionParams, excess: float) -> None:
    s_lo = p.rho_0 * (1.0 + excess)
    q, v, a, qo, vo, ao, r = data.draw(obstacle_state(ndim, s_lo, s_lo, -5.0, 5.0))
    t = repulsion(q, v, a, qo, vo, ao, float(r), p)
    assert t.case.tolist() == [3] and not t.active.any() and _all_terms_zero(t)


@NDIMS
@SETTINGS
@given(data=st.data(), p=REP)
def test_repulsion_zero_when_receding(ndim: int, data: st.DataObject,
                                      p: RepulsionParams) -> None:
    # any distance, including touching and overlapping; v_ro <= -1e-6 (receding)
    q, v, a, qo, vo, ao, r = data.draw(obstacle_state(ndim, -1.0, 10.0, -5.0, -1e-6))
    t = repulsion(q, v, a, qo, vo, ao, float(r), p)
    assert t.case.tolist() == [3] and not t.active.any() and _all_terms_zero(t)


@NDIMS
@SETTINGS
@given(data=st.data(), p=REP)
def test_repulsive_terms_point_away_or_sideways(ndim: int, data: st.DataObject,
                                                p: RepulsionParams) -> None:
    # closing (v_ro >= 1e-3) within range, including touching and overlapping (s < 0)
    q, v, a, qo, vo, ao, r = data.draw(obstacle_state(ndim, -1.0, p.rho_0 - 1e-6, 1e-3, 5.0))
    t = repulsion(q, v, a, qo, vo, ao, float(r), p)
    assert t.active.tolist() == [True]
    e_or = (q - qo[0]) / np.linalg.norm(q - qo[0])
    for f in (t.f_q1[0], t.f_v[0]):
        along = float(f @ e_or)
        assert along > 0.0                                          # away from the obstacle
        assert np.linalg.norm(f - along * e_or) <= 1e-9 * along     # and only away
    if t.case[0] == 1:
        assert float(t.f_a[0] @ e_or) > 0.0
    for f in (t.f_q2[0], t.f_q3[0]):                                # (26)-(27): sideways
        assert abs(float(f @ e_or)) <= 1e-9 * (1.0 + float(np.linalg.norm(f)))


# ---------------------------------------------------------------------------------------
# finite for any finite input

ANY = st.floats(allow_nan=False, allow_infinity=False)


def any_vec(ndim: int) -> st.SearchStrategy[Array]:
    return hnp.arrays(np.float64, ndim, elements=ANY)


def any_rows(m: int, ndim: int) -> st.SearchStrategy[Array]:
    return hnp.arrays(np.float64, (m, ndim), elements=ANY)


def gain() -> st.SearchStrategy[float]:
    return st.floats(1e-12, 1e12)


@NDIMS
@SETTINGS
@given(data=st.data(), r_rob=st.floats(0.0, 1e308))
def test_every_force_is_finite_for_any_finite_state(ndim: int, data: st.DataObject,
                                                    r_rob: float) -> None:
    exps = st.floats(1e-6, 100.0)
    att = AttractionParams(*(data.draw(gain()) for _ in range(3)), *(data.draw(exps)
                                                                     for _ in range(3)))
    rep = RepulsionParams(data.draw(gain()), data.draw(gain()), data.draw(gain()),
                          rho_0=data.draw(st.floats(1e-9, 1e9)),
                          min_distance_m=data.draw(st.floats(1e-12, 1.0)))
    kh = KhatibParams(data.draw(gain()), data.draw(gain()), data.draw(st.floats(1e-9, 1e9)))
    gc = GeCuiParams(data.draw(gain()), data.draw(gain()), data.draw(exps), data.draw(exps),
                     data.draw(gain()), data.draw(st.floats(1e-9, 1e9)),
                     data.draw(st.floats(1e-9, 1e9)))
    q, v, a, q_g, v_g, a_g = (data.draw(any_vec(ndim)) for _ in range(6))
    m = data.draw(st.integers(0, 3))
    qo, vo, ao = (data.draw(any_rows(m, ndim)) for _ in range(3))
    if m and data.draw(st.booleans()):
        qo[0] = q  # the robot exactly on an obstacle point
    outs = [attraction(q, v, a, q_g, v_g, a_g, att).total,
            repulsion(q, v, a, qo, vo, ao, r_rob, rep).total,
            repulsion(q, v, a, qo, vo, ao, r_rob, rep, inside=np.ones(m, bool)).total,
            khatib_attraction(q, q_g, kh), khatib_repulsion(q, qo, r_rob, kh).total,
            ge_cui_attraction(q, v, q_g, v_g, gc).total,
            ge_cui_repulsion(q, v, qo, vo, r_rob, gc).total]
    t = repulsion(q, v, a, qo, vo, ao, r_rob, rep)
    outs += [t.f_q1, t.f_q2, t.f_q3, t.f_v, t.f_a]
    for out in outs:
        assert np.all(np.isfinite(out)), out
