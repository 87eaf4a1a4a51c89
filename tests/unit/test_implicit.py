"""The implicit scheme m a = F(a): closed forms against hand-derived values and Newton's
method, and the smooth switch of eq. (19) removing the solve's converged=False cases.

Hand-derived state (2-D, k = 2, alpha = (2, 4, 6), eta = (12, 15, 15), rho_0 = 4, m = 10):
robot at the origin with v = (2, 1), R_rob = 1; a point obstacle at (3, 0), at rest,
accelerating with a_obs. Then rho = 3, s = 2, e_ro = (1, 0), e_or = (-1, 0), v_ro = 2 > 0
(active), v_perp = (0, 1), P = I - e_ro e_ro^T = diag(0, 1). Goal at rest at (10, 0).

    F_att_q = 2 alpha_q (q_g - q) = (40, 0)       F_att_v = -2 alpha_v v = (-16, -8)
    F_att_a = -2 alpha_a a = -12 a                F_rep_q1 = eta_1 / s^2 e_or = (-3, 0)
    F_rep_q2 = eta_2 v_perp / rho = (0, 5)        F_rep_v = eta_2 e_or = (-15, 0)
    case 1 (a_ro = a_x - a_obs_x > 0): F_rep_q3 = eta_3 P (a - a_obs) / rho = (0, 5 a_y),
                                       F_rep_a = eta_3 e_or = (-15, 0)

Case 1 (a_obs = (-3, 0)): 10 a_x = 40 - 16 - 3 - 15 - 15 - 12 a_x -> a_x = -9/22 (a_ro =
2.59 > 0, consistent); 10 a_y = -8 + 5 + 5 a_y - 12 a_y -> a_y = -3/17.
Case 2 (a_obs = (3, 0)): 10 a_x = 40 - 16 - 3 - 15 - 12 a_x -> a_x = 6/22 (a_ro < 0,
consistent); 10 a_y = -8 + 5 - 12 a_y -> a_y = -3/22.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from apf_mav.core import implicit
from apf_mav.core.forces import FieldInput, Yin2009
from apf_mav.core.params import PlannerConfig, SchemeConfig
from apf_mav.core.planner import Planner
from apf_mav.core.repulsion import closing_acc
from apf_mav.core.types import Obstacles, RobotState, TargetState

pytestmark = pytest.mark.unit

M = 10.0
BIG = 1e6
GAINS = {"alpha_q": 2.0, "alpha_v": 4.0, "alpha_a": 6.0, "eta_1": 12.0, "eta_2": 15.0,
         "eta_3": 15.0, "rho_0": 4.0}


def cfg(r_rob: float = 1.0, **yin: float) -> PlannerConfig:
    """The field alone: unlimited, no local-minimum monitor, no safety filter."""
    return PlannerConfig.from_mapping({
        "yin2009": {**GAINS, **yin}, "local_minimum": {"enabled": False},
        "vehicle": {"robot_radius_m": r_rob, "max_speed_m_s": BIG, "max_accel_m_s2": BIG},
        "safety": {"mode": "off"}})


def hand_step(a_obs: tuple[float, float], **yin: float) -> np.ndarray:
    planner = Planner(cfg(**yin), 2)
    obs = Obstacles(np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.array([a_obs]), np.zeros(1))
    goal = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    s = planner.step(RobotState(np.zeros(2), np.array([2.0, 1.0])), goal, obs, 0.0, 0.3)
    assert s.converged and s.repulsing == 1
    np.testing.assert_allclose(s.force_n, M * s.robot_acc_m_s2, rtol=0, atol=1e-12)
    return s.robot_acc_m_s2


def test_closed_form_case_1_against_hand_values() -> None:
    np.testing.assert_allclose(hand_step((-3.0, 0.0)), [-9 / 22, -3 / 17], rtol=0, atol=1e-13)


def test_closed_form_case_2_against_hand_values() -> None:
    np.testing.assert_allclose(hand_step((3.0, 0.0)), [6 / 22, -3 / 22], rtol=0, atol=1e-13)


def test_smooth_switch_keeps_the_solution_away_from_the_switch() -> None:
    """Past the ramp (a_ro = 2.59 >= w_a; v_ro = 2 >= w_v) the smoothed field is the
    paper's: the same hand values."""
    a = hand_step((-3.0, 0.0), switch_width_a_m_s2=1.0, switch_width_v_m_s=1.5)
    np.testing.assert_allclose(a, [-9 / 22, -3 / 17], rtol=0, atol=1e-13)


# -- closed form against Newton's method ---------------------------------------------------


@st.composite
def tick(draw: st.DrawFn) -> tuple[Yin2009, FieldInput, np.ndarray]:
    """A random 2-D or 3-D tick with 1-3 point obstacles 1.5-6 m away, closing or not."""
    n = draw(st.sampled_from([2, 3]))
    num = st.floats(-3.0, 3.0)
    m = draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    dirs = rng.normal(size=(m, n))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = dirs * rng.uniform(1.5, 6.0, size=(m, 1))
    widths = draw(st.sampled_from([(0.0, 0.0), (0.0, 0.5), (0.3, 0.5)]))
    c = cfg(r_rob=0.5, switch_width_v_m_s=widths[0], switch_width_a_m_s2=widths[1])
    model = Yin2009(c.yin2009, c.vehicle.mass, c.vehicle.robot_radius_m, c.scheme)
    goal = TargetState(rng.uniform(-10, 10, n), rng.uniform(-2, 2, n), rng.uniform(-1, 1, n))
    x = FieldInput(np.zeros(n), np.array([draw(num) for _ in range(n)]), goal, points,
                   rng.uniform(-2, 2, (m, n)), rng.uniform(-3, 3, (m, n)), np.zeros(m, bool))
    return model, x, rng.uniform(-3, 3, n)


SOLVE = settings(max_examples=200, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])


@SOLVE
@given(t=tick())
def test_closed_form_reproduces_newtons_root(t: tuple[Yin2009, FieldInput, np.ndarray]
                                             ) -> None:
    """Where Newton's method converges, the linear solve with the cases Newton ended in
    gives the same acceleration, and :func:`implicit.solve` finds a root too."""
    model, x, a_prev = t
    field = model.field_at(x)
    assume(np.any(field.active))
    scheme = SchemeConfig(max_iter=200)
    a_n, f_n, ok = implicit.newton_balance(field.force, field.jacobian, a_prev,
                                           field.force(a_prev), M, scheme, continuous=True)
    assume(ok)
    assert field.rep is not None
    a_ro = closing_acc(field.rep, a_n)
    w_a = field.rep.p.switch_width_a_m_s2
    assume(np.all((np.abs(a_ro) > 1e-6) & ((a_ro <= 0.0) | (a_ro >= w_a + 1e-6))))
    found = implicit.affine_balance(field, field.rep.active & (a_ro > 0.0), M)
    assert found is not None
    np.testing.assert_allclose(found[0], a_n, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(found[1], f_n, rtol=1e-7, atol=1e-7)
    a, f, converged = implicit.solve(field, a_prev, M, SchemeConfig())
    assert converged and np.linalg.norm(M * a - f) <= 1e-8 * M * max(1.0, np.linalg.norm(a))


# -- the smooth switch removes converged=False ----------------------------------------------

# Case 2's balance has a_ro > 0 and case 1's a_ro <= 0: eq. (30) jumps across a_ro = 0 and
# m a = F(a) has no solution with the paper's switch (tests/unit/test_planner.py shows the
# planner reporting it).
NO_ROOT = (np.array([0.0, 0.0]), np.array([1.0, 0.2]),
           Obstacles(np.array([[3.0, 0.5]]), np.array([[-0.5, 0.0]]), np.array([[0.0, 0.3]]),
                     np.array([0.5])))


@pytest.mark.parametrize("w_a", [0.0, 0.1, 0.5, 2.0])
def test_smooth_case_switch_gives_the_balance_a_root(w_a: float) -> None:
    q, v, obs = NO_ROOT
    c = PlannerConfig.from_mapping({
        "yin2009": {"alpha_q": 2.0, "alpha_v": 4.0, "alpha_a": 6.0,
                    "switch_width_a_m_s2": w_a},
        "vehicle": {"max_speed_m_s": 5.0, "max_accel_m_s2": 3.0},
        "local_minimum": {"enabled": False}})
    planner = Planner(c, 2)
    goal = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    s = planner.step(RobotState(q, v), goal, obs, 0.0, 0.3)
    assert s.converged == (w_a > 0.0)
    if w_a > 0.0:
        model = Yin2009(c.yin2009, M, c.vehicle.robot_radius_m, c.scheme)
        centre, radius = obs.pos_m[0], obs.radius_m[0]
        point = centre + radius * (q - centre) / np.linalg.norm(q - centre)
        field = model.field_at(FieldInput(q, v, goal, point[None], obs.vel_m_s, obs.acc_m_s2,
                                          np.zeros(1, bool)))
        a = s.robot_acc_m_s2
        np.testing.assert_allclose(M * a, field.force(a), rtol=0, atol=1e-9)
        assert field.rep is not None
        assert 0.0 < float(closing_acc(field.rep, a)[0]) < w_a  # the root is in the ramp


@st.composite
def coercive_tick(draw: st.DrawFn) -> tuple[Yin2009, FieldInput, np.ndarray]:
    _, x, a_prev = draw(tick())
    w_v, w_a = draw(st.sampled_from([(0.0, 0.1), (0.0, 0.5), (0.3, 0.5), (0.5, 1.0)]))
    c = cfg(r_rob=0.5, switch_width_v_m_s=w_v, switch_width_a_m_s2=w_a)
    return Yin2009(c.yin2009, M, 0.5, c.scheme), x, a_prev


@SOLVE
@given(t=coercive_tick())
def test_smooth_switch_always_converges_where_the_balance_is_coercive(
        t: tuple[Yin2009, FieldInput, np.ndarray]) -> None:
    """With w_a > 0 F is continuous in a. Where sum(s eta_3 / rho) < m + 2 alpha_a, each
    region's linear part ((m + 2 alpha_a) I - sum s eta_3 P / rho) is positive definite, so
    r(a) . a > 0 for large |a| and a root exists (a degree argument); the solve finds it.
    (Beyond that bound F_rep_q3 feeds the perpendicular acceleration back faster than the
    attraction damps it, and the balance may have no bounded root.)"""
    model, x, a_prev = t
    field = model.field_at(x)
    assert field.rep is not None
    rep = field.rep
    assume(np.any(rep.active))
    assume(float(np.sum((rep.s * rep.p.eta_3 / rep.rho_c)[rep.active]))
           <= 0.8 * (M + 2 * GAINS["alpha_a"]))
    a, f, converged = implicit.solve(field, a_prev, M, SchemeConfig())
    assert converged
    tol = 1e-8 * M * max(1.0, float(np.linalg.norm(a)))
    np.testing.assert_allclose(M * a, field.force(a), rtol=0, atol=tol)
    np.testing.assert_allclose(f, field.force(a), rtol=0, atol=tol)


def test_step_trusted_equals_step_on_checked_inputs() -> None:
    q, v, obs = NO_ROOT
    goal = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    a, b = Planner(cfg(), 2), Planner(cfg(), 2)
    for k in range(5):
        sa = a.step(RobotState(q, v), goal, obs, 0.3 * k, 0.3)
        sb = b.step_trusted(RobotState(q, v), goal, obs, 0.3 * k, 0.3)
        np.testing.assert_array_equal(sa.vel_cmd_m_s, sb.vel_cmd_m_s)
        np.testing.assert_array_equal(sa.robot_acc_m_s2, sb.robot_acc_m_s2)
        assert sa.safety is None and sb.safety is None
