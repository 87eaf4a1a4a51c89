"""The goal-scaled (GNRON-free) repulsion against central finite differences.

``F' = -(grad_q + grad_v + grad_a)(f U)`` for Yin's (19) and Ge & Cui's potential and
``-grad_q (f U)`` for Khatib's (``apf_mav.core.goal_scaling``), with ``f`` the goal factor
of position and velocity, at random states drawn by hypothesis, 2-D and 3-D, with the
obstacle point held fixed (as in the paper's derivation) and the states inside one case
of each piecewise potential. The factor's own gradients against finite differences too.
Same tolerances as ``test_field_gradients.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from gradcheck import assert_close, fd_grad, perpendicular, unit, vec
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apf_mav.core.baselines import (
    GeCuiParams,
    KhatibParams,
    ge_cui_repulsion,
    ge_cui_repulsion_potential,
    khatib_repulsion,
    khatib_repulsion_potential,
)
from apf_mav.core.goal_scaling import (
    goal_factor,
    scale_ge_cui,
    scale_khatib,
    scaled_repulsion,
    scaled_repulsion_potential,
)
from apf_mav.core.reach_config import GoalScalingConfig
from apf_mav.core.repulsion import RepulsionParams

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=120, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
NDIMS = pytest.mark.parametrize("ndim", [2, 3])
Array = np.ndarray


@st.composite
def scaling(draw: st.DrawFn) -> GoalScalingConfig:
    return GoalScalingConfig(enabled=True, distance_m=draw(st.floats(0.5, 5.0)),
                             exponent=draw(st.floats(1.0, 4.0)),
                             velocity_time_s=draw(st.floats(0.0, 2.0)))


@st.composite
def goal_near(draw: st.DrawFn, q: Array, v: Array) -> tuple[Array, Array]:
    """A goal at least 0.1 m (in the factor's distance) from the robot's state."""
    dq = draw(vec(q.size, 6.0))
    if float(np.linalg.norm(dq)) < 0.1:
        dq = np.eye(q.size)[0] * 0.1
    return q - dq, v - draw(vec(q.size, 3.0))


@NDIMS
@SETTINGS
@given(data=st.data(), cfg=scaling())
def test_goal_factor_gradients_are_its_finite_differences(ndim: int, data: st.DataObject,
                                                          cfg: GoalScalingConfig) -> None:
    q, v = data.draw(vec(ndim)), data.draw(vec(ndim))
    q_g, v_g = data.draw(goal_near(q, v))
    gf = goal_factor(q, v, q_g, v_g, cfg)
    assert 0.0 < gf.f < 1.0
    assert_close(gf.grad_q, fd_grad(lambda x: goal_factor(x, v, q_g, v_g, cfg).f, q))
    assert_close(gf.grad_v, fd_grad(lambda x: goal_factor(q, x, q_g, v_g, cfg).f, v))


@st.composite
def yin_state(draw: st.DrawFn, ndim: int, case: int) -> dict[str, object]:
    """A closing state inside case 1 or 2 of eq. (19), with margins."""
    p = RepulsionParams(eta_1=draw(st.floats(0.1, 20.0)), eta_2=draw(st.floats(0.1, 20.0)),
                        eta_3=draw(st.floats(0.1, 20.0)), rho_0=draw(st.floats(1.0, 6.0)))
    r_rob = draw(st.floats(0.0, 1.0))
    s = draw(st.floats(max(0.05, 0.25 - r_rob), p.rho_0 - 0.01))
    q, e = draw(vec(ndim)), draw(unit(ndim))
    v_ro = draw(st.floats(0.01, 5.0))
    a_ro = draw(st.floats(0.01, 5.0)) * (1.0 if case == 1 else -1.0)
    v_obs, a_obs = draw(vec(ndim, 5.0)), draw(vec(ndim, 5.0))
    v = v_obs + v_ro * e + draw(perpendicular(e, 5.0))
    a = a_obs + a_ro * e + draw(perpendicular(e, 5.0))
    return dict(q=q, v=v, a=a, q_obs=(q + (r_rob + s) * e)[None], v_obs=v_obs[None],
                a_obs=a_obs[None], r_rob=r_rob, p=p)


@NDIMS
@pytest.mark.parametrize("case", [1, 2])
@SETTINGS
@given(data=st.data(), cfg=scaling())
def test_scaled_yin_repulsion_is_the_negative_gradient_in_q_v_and_a(
        ndim: int, case: int, data: st.DataObject, cfg: GoalScalingConfig) -> None:
    s = data.draw(yin_state(ndim, case))
    q, v, a = (np.asarray(s[k]) for k in ("q", "v", "a"))
    q_g, v_g = data.draw(goal_near(q, v))
    force = scaled_repulsion(**s, q_g=q_g, v_g=v_g, cfg=cfg)  # type: ignore[arg-type]
    rest = {k: s[k] for k in ("q_obs", "v_obs", "a_obs", "r_rob", "p")}

    def u(qq: Array, vv: Array, aa: Array) -> float:
        return scaled_repulsion_potential(qq, vv, aa, **rest, q_g=q_g, v_g=v_g,  # type: ignore[arg-type]
                                          cfg=cfg)

    neg = -(fd_grad(lambda x: u(x, v, a), q) + fd_grad(lambda x: u(q, x, a), v)
            + fd_grad(lambda x: u(q, v, x), a))
    assert_close(force, neg)


@NDIMS
@SETTINGS
@given(data=st.data(), cfg=scaling())
def test_scaled_ge_cui_repulsion_is_the_negative_gradient_in_q_and_v(
        ndim: int, data: st.DataObject, cfg: GoalScalingConfig) -> None:
    p = GeCuiParams(alpha_p=1.0, alpha_v=1.0, m=2.0, n=2.0, eta=data.draw(st.floats(0.1, 20.0)),
                    rho_0=data.draw(st.floats(1.0, 6.0)), a_max=data.draw(st.floats(0.5, 5.0)))
    r_rob = data.draw(st.floats(0.0, 1.0))
    v_ro = data.draw(st.floats(0.01, 4.0))
    gap = data.draw(st.floats(0.05, p.rho_0 - 0.05))
    q, e = data.draw(vec(ndim)), data.draw(unit(ndim))
    v_obs = data.draw(vec(ndim, 5.0))
    v = v_obs + v_ro * e + data.draw(perpendicular(e, 5.0))
    q_obs = (q + (r_rob + gap + v_ro * v_ro / (2.0 * p.a_max)) * e)[None]
    q_g, v_g = data.draw(goal_near(q, v))
    gf = goal_factor(q, v, q_g, v_g, cfg)
    force = scale_ge_cui(ge_cui_repulsion(q, v, q_obs, v_obs[None], r_rob, p), p, gf)

    def u(qq: Array, vv: Array) -> float:
        f = goal_factor(qq, vv, q_g, v_g, cfg).f
        return f * float(ge_cui_repulsion_potential(qq, vv, q_obs, v_obs[None], r_rob, p)[0])

    assert_close(force, -(fd_grad(lambda x: u(x, v), q) + fd_grad(lambda x: u(q, x), v)))


@NDIMS
@SETTINGS
@given(data=st.data(), cfg=scaling())
def test_scaled_khatib_repulsion_is_the_negative_position_gradient(
        ndim: int, data: st.DataObject, cfg: GoalScalingConfig) -> None:
    p = KhatibParams(xi=1.0, eta=data.draw(st.floats(0.1, 20.0)),
                     rho_0=data.draw(st.floats(1.0, 6.0)))
    r_rob = data.draw(st.floats(0.0, 1.0))
    q, v = data.draw(vec(ndim)), data.draw(vec(ndim))
    s = data.draw(st.floats(0.05, p.rho_0 - 0.01))
    q_obs = (q + (r_rob + s) * data.draw(unit(ndim)))[None]
    q_g, v_g = data.draw(goal_near(q, v))
    force = scale_khatib(khatib_repulsion(q, q_obs, r_rob, p), p,
                         goal_factor(q, v, q_g, v_g, cfg))

    def u(qq: Array) -> float:
        f = goal_factor(qq, v, q_g, v_g, cfg).f
        return f * float(khatib_repulsion_potential(qq, q_obs, r_rob, p)[0])

    assert_close(force, -fd_grad(u, q))
