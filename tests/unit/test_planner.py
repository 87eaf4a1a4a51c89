"""The planner step: configuration, schemes, limits, inputs, and the damping analysis.

The damping analysis (Yin et al. 2009, eqs. (34)-(37)) for i = j = k = 2 without obstacles.
The paper sets F_att = 0 and gets e'' + (alpha_v/alpha_a) e' + (alpha_q/alpha_a) e = 0,
eps = alpha_v / (2 sqrt(alpha_q alpha_a)), omega = sqrt(alpha_q / alpha_a). The robot it
simulates, though, obeys m a = F (eq. 5): with e = q_g - q and a = a_g - e'',

    (m + 2 alpha_a) e'' + 2 alpha_v e' + 2 alpha_q e = m a_g,

so the closed loop is second order with eps_cl = alpha_v / sqrt(2 alpha_q (m + 2 alpha_a))
and omega_cl = sqrt(2 alpha_q / (m + 2 alpha_a)) (the paper's values are its m -> 0 limit).
The discrete process (dt = 0.3 s, v_cmd = v + a dt, q += v_cmd dt) changes it again; its
exact characteristic roots are derived below per scheme, and the tests check the runner's
trajectories against them exactly, and the measured overshoot and settling against the
second-order formulas of the equivalent continuous roots.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.field import AttractionParams, RepulsionParams, attraction, repulsion
from apf_mav.core.params import PlannerConfig
from apf_mav.core.planner import Planner
from apf_mav.core.types import Obstacles, PlannerError, RobotState, TargetState

pytestmark = pytest.mark.unit

DT = 0.3
M = 10.0
BIG = 1e6  # "paper: unlimited"


def config(*, model: str = "yin2009", scheme: str = "implicit",
           vehicle: dict[str, float] | None = None, **yin: float) -> PlannerConfig:
    """Unlimited speed and acceleration, no local-minimum monitor, no safety filter (the
    field alone), ``yin`` the ``[planner.yin2009]`` keys."""
    return PlannerConfig.from_mapping({
        "model": model, "yin2009": yin, "scheme": {"acceleration": scheme},
        "vehicle": {"max_speed_m_s": BIG, "max_accel_m_s2": BIG, **(vehicle or {})},
        "local_minimum": {"enabled": False}, "safety": {"mode": "off"}})


def regulate(cfg: PlannerConfig, q0: float, steps: int) -> np.ndarray:
    """Closed loop to a goal at rest at the origin from (q0, 0) at rest; rows (q, v, a)."""
    planner = Planner(cfg, 2)
    q, v = np.array([q0, 0.0]), np.zeros(2)
    goal = TargetState(np.zeros(2), np.zeros(2), np.zeros(2))
    out = []
    for n in range(steps):
        step = planner.step(RobotState(q, v), goal, Obstacles.empty(2), n * DT, DT)
        out.append((q[0], v[0], step.robot_acc_m_s2[0]))
        assert abs(q[1]) < 1e-12 and step.converged
        q, v = q + step.vel_cmd_m_s * DT, step.vel_cmd_m_s
    return np.array(out)


def implicit_matrix(aq: float, av: float, aa: float) -> np.ndarray:
    """State (q, v) per axis: a = -(2 aq q + 2 av v) / (m + 2 aa) (closed form), v' = v +
    a dt, q' = q + v' dt. Characteristic polynomial z^2 - (2 - c_v dt - c_q dt^2) z +
    (1 - c_v dt) with c_q = 2 aq / M, c_v = 2 av / M, M = m + 2 aa."""
    mm = M + 2 * aa
    cq, cv = 2 * aq / mm, 2 * av / mm
    return np.array([[1 - DT * DT * cq, DT - DT * DT * cv], [-DT * cq, 1 - DT * cv]])


def explicit_matrix(aq: float, av: float, aa: float) -> np.ndarray:
    """State (q, v, a): a' = -(2 aq q + 2 av v + 2 aa a) / m (eq. 5 with F of the old a),
    v' = v + a' dt, q' = q + v' dt."""
    r = np.array([-2 * aq / M, -2 * av / M, -2 * aa / M])
    a_row = r
    v_row = np.array([0.0, 1.0, 0.0]) + DT * a_row
    q_row = np.array([1.0, 0.0, 0.0]) + DT * v_row
    return np.vstack([q_row, v_row, a_row])


def equivalent(root: complex) -> tuple[float, float]:
    """(eps, omega) of the continuous pair s = ln(z) / dt."""
    s = np.log(complex(root)) / DT
    return -s.real / abs(s), abs(s)


def dominant_pair(matrix: np.ndarray) -> complex:
    roots = np.linalg.eigvals(matrix)
    cplx = [z for z in roots if z.imag > 1e-12]
    return complex(max(cplx, key=abs)) if cplx else complex(max(roots, key=abs))


def overshoot_and_settling(q: np.ndarray, q0: float) -> tuple[float, float]:
    """Largest excursion past the goal (fraction of q0) and 2 % settling time (s)."""
    over = max(0.0, float(-q.min()) / q0)
    outside = np.flatnonzero(np.abs(q) > 0.02 * q0)
    return over, float((outside[-1] + 1) * DT)


# -- damping analysis, eqs. (34)-(37) -------------------------------------------------------

FIG7 = (3.0, 0.5, 0.5)
OVERDAMPED = (0.5, 5.0, 3.0)  # paper eps = 2.04, closed loop eps_cl = 1.25


@pytest.mark.parametrize("scheme", ["implicit", "explicit"])
@pytest.mark.parametrize("gains", [FIG7, (2.0, 4.0, 3.0), OVERDAMPED])
def test_closed_loop_is_exactly_the_derived_discrete_system(scheme: str,
                                                            gains: tuple[float, ...]) -> None:
    aq, av, aa = gains
    rows = regulate(config(alpha_q=aq, alpha_v=av, alpha_a=aa, scheme=scheme),
                    10.0, 120)
    if scheme == "implicit":
        mat, x = implicit_matrix(aq, av, aa), np.array([10.0, 0.0])
    else:
        mat, x = explicit_matrix(aq, av, aa), np.array([10.0, 0.0, 0.0])
    predicted = []
    for _ in range(len(rows)):
        predicted.append(x[0])
        x = mat @ x
    np.testing.assert_allclose(rows[:, 0], predicted, rtol=0, atol=1e-9)


def test_fig7_gains_are_underdamped_with_the_predicted_overshoot_and_settling() -> None:
    aq, av, aa = FIG7
    paper_eps = av / (2 * math.sqrt(aq * aa))
    eps_cl = av / math.sqrt(2 * aq * (M + 2 * aa))
    omega_cl = math.sqrt(2 * aq / (M + 2 * aa))
    assert paper_eps == pytest.approx(0.204, abs=1e-3) and eps_cl == pytest.approx(0.0615, 1e-3)
    rows = regulate(config(alpha_q=aq, alpha_v=av, alpha_a=aa), 10.0, 1000)
    over, settle = overshoot_and_settling(rows[:, 0], 10.0)
    eps_d, omega_d = equivalent(dominant_pair(implicit_matrix(aq, av, aa)))
    # the discrete roots against the continuous closed loop: semi-implicit Euler has
    # |z|^2 = 1 - c_v dt, so the decay rate eps*omega is off by ~ c_v dt / 2 (1.4 % here),
    # and the frequency by O((omega dt)^2) (0.5 %); allow twice that
    cv = 2 * av / (M + 2 * aa)
    assert eps_d * omega_d == pytest.approx(eps_cl * omega_cl, rel=cv * DT)
    assert omega_d == pytest.approx(omega_cl, rel=(omega_cl * DT) ** 2 / 4 + cv * DT)
    # the overshoot of an initial offset: exp(-pi eps / sqrt(1 - eps^2)); sampled every
    # dt = omega dt / (2 pi) = 3.5 % of a period, so the sampled peak is within
    # (omega_d dt)^2 / 8 = 0.6 % of the true one; the second-order formula's own error
    # (the discrete zero) is of order c_v dt; 3 % covers both
    predicted_over = math.exp(-math.pi * eps_d / math.sqrt(1 - eps_d ** 2))
    assert over == pytest.approx(predicted_over, rel=0.03)
    assert over > 0.7  # strongly oscillating, as the paper says of Fig. 7
    # settling: the envelope e^(-eps omega t) / sqrt(1 - eps^2) reaches 2 %; the last
    # excursion past 2 % is a peak at most half a period before that, plus one sample
    envelope_t = math.log(1 / (0.02 * math.sqrt(1 - eps_d ** 2))) / (eps_d * omega_d)
    half_period = math.pi / (omega_d * math.sqrt(1 - eps_d ** 2))
    assert envelope_t - half_period - DT <= settle <= envelope_t + DT
    # the paper's massless eps would predict a much smaller overshoot: it is not the one
    assert over > 1.5 * math.exp(-math.pi * paper_eps / math.sqrt(1 - paper_eps ** 2))


def test_eps_above_one_gives_no_overshoot_and_real_roots() -> None:
    aq, av, aa = OVERDAMPED
    assert av / (2 * math.sqrt(aq * aa)) > 1.0
    assert av / math.sqrt(2 * aq * (M + 2 * aa)) > 1.0
    roots = np.linalg.eigvals(implicit_matrix(aq, av, aa))
    assert np.all(np.abs(roots.imag) < 1e-12) and np.all(roots.real > 0)
    rows = regulate(config(alpha_q=aq, alpha_v=av, alpha_a=aa), 10.0, 400)
    q = rows[:, 0]
    assert np.all(q > 0.0)                   # never past the goal: no overshoot
    assert np.all(np.diff(q) <= 1e-12)       # monotone approach
    assert q[-1] < 0.02 * 10.0               # and it does converge
    # slow: the 2 % settling time is near the slow real root's time constant
    slow = float(max(roots.real))
    settle_pred = math.log(0.02) / math.log(slow) * DT
    _, settle = overshoot_and_settling(q, 10.0)
    assert settle == pytest.approx(settle_pred, rel=0.25)


# -- the explicit scheme's divergence and the implicit solve -------------------------------


def test_explicit_scheme_diverges_when_acceleration_feedback_reaches_one() -> None:
    for aa in (5.0, 6.0):  # 2 alpha_a / m = 1.0, 1.2
        assert max(abs(np.linalg.eigvals(explicit_matrix(2.0, 4.0, aa)))) > 1.0
        rows = regulate(config(alpha_q=2.0, alpha_v=4.0, alpha_a=aa,
                               scheme="explicit"), 10.0, 120)
        assert abs(rows[-1, 2]) > 1e3 * abs(rows[5, 2])   # |a| grows without bound
        assert np.all(np.isfinite(rows))
        rows_i = regulate(config(alpha_q=2.0, alpha_v=4.0, alpha_a=aa,
                                 scheme="implicit"), 10.0, 400)
        assert abs(rows_i[-1, 0]) < 0.05 and abs(rows_i[-1, 2]) < 0.01


def test_explicit_with_limits_stays_finite_and_within_limits() -> None:
    cfg = config(alpha_q=2.0, alpha_v=4.0, alpha_a=6.0, scheme="explicit",
                 vehicle={"max_speed_m_s": 3.0, "max_accel_m_s2": 2.0})
    planner = Planner(cfg, 2)
    q, v = np.array([10.0, 0.0]), np.zeros(2)
    goal = TargetState(np.zeros(2), np.zeros(2), np.zeros(2))
    for n in range(200):
        s = planner.step(RobotState(q, v), goal, Obstacles.empty(2), n * DT, DT)
        assert np.linalg.norm(s.vel_cmd_m_s) <= 3.0 + 1e-12
        assert np.linalg.norm(s.acc_cmd_m_s2) <= 2.0 + 1e-12
        q, v = q + s.vel_cmd_m_s * DT, s.vel_cmd_m_s


def test_implicit_k2_closed_form_matches_the_paper_formula() -> None:
    cfg = config(alpha_q=2.0, alpha_v=4.0, alpha_a=6.0)
    p = AttractionParams(2.0, 4.0, 6.0, 2.0, 2.0, 2.0)
    q, v = np.array([1.0, -2.0]), np.array([0.5, 0.3])
    g = TargetState(np.array([4.0, 1.0]), np.array([0.2, -0.1]), np.array([0.4, -0.2]))
    step = Planner(cfg, 2).step(RobotState(q, v), g, Obstacles.empty(2), 0.0, DT)
    f_rest = 2 * 2.0 * (g.pos_m - q) + 2 * 4.0 * (g.vel_m_s - v)
    expected = (f_rest + 2 * 6.0 * g.acc_m_s2) / (M + 2 * 6.0)
    np.testing.assert_allclose(step.robot_acc_m_s2, expected, atol=1e-12)
    # and it is a fixed point of Fig. 1's iteration: m a = F(a)
    f = attraction(q, v, expected, g.pos_m, g.vel_m_s, g.acc_m_s2, p).total
    np.testing.assert_allclose(M * expected, f, atol=1e-9)


@pytest.mark.parametrize("k", [0.5, 1.0, 1.5, 2.5, 3.0])
def test_implicit_attraction_only_solves_the_force_balance_for_any_k(k: float) -> None:
    p = AttractionParams(2.0, 4.0, 3.0, 2.0, 2.0, k)
    cfg = config(alpha_q=2.0, alpha_v=4.0, alpha_a=3.0, k=k)
    q, v = np.array([1.0, -2.0, 0.5]), np.array([0.5, 0.3, 0.0])
    g = TargetState(np.array([4.0, 1.0, 0.0]), np.array([0.2, -0.1, 0.1]),
                    np.array([0.4, -0.2, 0.0]))
    step = Planner(cfg, 3).step(RobotState(q, v), g, Obstacles.empty(3), 0.0, DT)
    a = step.robot_acc_m_s2
    residual = M * a - attraction(q, v, a, g.pos_m, g.vel_m_s, g.acc_m_s2, p).total
    if k > 1.0:
        assert np.linalg.norm(residual) < 1e-8
    else:
        # k <= 1: where no smooth balance exists, a = a_g (the subgradient solution)
        assert np.linalg.norm(residual) < 1e-8 or np.allclose(a, g.acc_m_s2)
    assert step.converged


def _yin_force(q: np.ndarray, v: np.ndarray, a: np.ndarray, g: TargetState, obs: Obstacles,
               cfg: PlannerConfig) -> np.ndarray:
    centre, r = obs.pos_m[0], obs.radius_m[0]
    point = centre + r * (q - centre) / np.linalg.norm(q - centre)
    y = cfg.yin2009
    att = attraction(q, v, a, g.pos_m, g.vel_m_s, g.acc_m_s2,
                     AttractionParams(y.alpha_q, y.alpha_v, y.alpha_a, 2, 2, 2))
    rep = repulsion(q, v, a, point[None], obs.vel_m_s, obs.acc_m_s2,
                    cfg.vehicle.robot_radius_m, RepulsionParams(y.eta_1, y.eta_2, y.eta_3, y.rho_0))
    return np.asarray(att.total + rep.total)


def test_implicit_with_active_repulsion_converges_to_the_force_balance() -> None:
    cfg = config(alpha_q=2.0, alpha_v=4.0, alpha_a=6.0)
    q, v = np.array([0.0, 0.0]), np.array([1.0, 0.2])
    g = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    # the obstacle accelerates toward the robot: a_ro > 0 at the solution (case 1 of (19))
    obs = Obstacles(np.array([[3.0, 0.5]]), np.array([[-0.5, 0.0]]), np.array([[-3.0, 0.0]]),
                    np.array([0.5]))
    step = Planner(cfg, 2).step(RobotState(q, v), g, obs, 0.0, DT)
    assert step.repulsing == 1 and step.converged
    a = step.robot_acc_m_s2
    f = _yin_force(q, v, a, g, obs, cfg)
    np.testing.assert_allclose(M * a, f, atol=1e-7)
    np.testing.assert_allclose(step.force_n, f, atol=1e-6)


def test_implicit_reports_no_fixed_point_across_the_case_switch() -> None:
    """Here case 2's balance has a_ro > 0 and case 1's a_ro <= 0: eq. (30) jumps across
    a_ro = 0 and m a = F(a) has no solution. The step says so and stays safe."""
    cfg = config(alpha_q=2.0, alpha_v=4.0, alpha_a=6.0,
                 vehicle={"max_speed_m_s": 5.0, "max_accel_m_s2": 3.0})
    q, v = np.array([0.0, 0.0]), np.array([1.0, 0.2])
    g = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    obs = Obstacles(np.array([[3.0, 0.5]]), np.array([[-0.5, 0.0]]), np.array([[0.0, 0.3]]),
                    np.array([0.5]))
    step = Planner(cfg, 2).step(RobotState(q, v), g, obs, 0.0, DT)
    assert step.repulsing == 1 and not step.converged
    assert np.all(np.isfinite(step.vel_cmd_m_s)) and np.all(np.isfinite(step.force_n))
    assert np.linalg.norm(step.acc_cmd_m_s2) <= 3.0 + 1e-12
    # the answer is the best iterate: its residual is no worse than the explicit guess's
    a = step.robot_acc_m_s2
    best = np.linalg.norm(M * a - _yin_force(q, v, a, g, obs, cfg))
    start = np.linalg.norm(-_yin_force(q, v, np.zeros(2), g, obs, cfg))
    assert best <= start


# -- setpoints, clearance, inputs -------------------------------------------------------------


def test_setpoint_is_v_plus_force_over_mass_dt_and_clearance_is_surface_to_surface() -> None:
    cfg = config(scheme="explicit", vehicle={"robot_radius_m": 0.7})
    planner = Planner(cfg, 2)
    q, v = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    g = TargetState(np.array([5.0, 0.0]), np.zeros(2), np.zeros(2))
    obs = Obstacles(np.array([[0.0, 10.0], [3.0, 0.0]]), np.zeros((2, 2)), np.zeros((2, 2)),
                    np.array([1.0, 0.5]))
    s = planner.step(RobotState(q, v), g, obs, 0.0, DT)
    assert s.min_clearance_m == pytest.approx(3.0 - 0.5 - 0.7)
    assert s.repulsing == 1 and list(s.active) == [False, True]
    np.testing.assert_allclose(s.acc_cmd_m_s2, s.force_n / M)
    np.testing.assert_allclose(s.vel_cmd_m_s, v + s.force_n / M * DT)
    assert s.mode == "field"
    # eq. (5): the next step sees a = F_last / m
    s2 = planner.step(RobotState(q, v), g, obs, DT, DT)
    np.testing.assert_allclose(s2.robot_acc_m_s2, s.force_n / M)


def test_polygon_obstacle_clearance_uses_the_polygon() -> None:
    cfg = config(vehicle={"robot_radius_m": 0.5})
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    obs = Obstacles(np.array([[4.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1),
                    polygons=(square,))
    g = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    s = Planner(cfg, 2).step(RobotState(np.zeros(2), np.array([1.0, 0.0])), g, obs, 0.0, DT)
    assert s.min_clearance_m == pytest.approx(3.0 - 0.5)
    assert s.repulsing == 1


@pytest.mark.parametrize("bad", [
    {"robot": RobotState(np.array([np.nan, 0.0]), np.zeros(2))},
    {"robot": RobotState(np.zeros(3), np.zeros(3))},
    {"goal": TargetState(np.zeros(2), np.array([np.inf, 0.0]), np.zeros(2))},
    {"obstacles": Obstacles(np.array([[1.0, np.nan]]), np.zeros((1, 2)), np.zeros((1, 2)),
                            np.ones(1))},
    {"obstacles": Obstacles(np.ones((2, 2)), np.zeros((1, 2)), np.zeros((2, 2)), np.ones(2))},
    {"obstacles": Obstacles(np.ones((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), -np.ones(1))},
    {"dt_s": 0.0},
    {"t_s": math.nan},
])
def test_bad_input_raises_planner_error_and_leaves_state_unchanged(bad: dict) -> None:
    planner = Planner(config(scheme="explicit"), 2)
    good = {"robot": RobotState(np.zeros(2), np.zeros(2)),
            "goal": TargetState(np.ones(2), np.zeros(2), np.zeros(2)),
            "obstacles": Obstacles.empty(2), "t_s": 0.0, "dt_s": DT}
    first = planner.step(**good)
    args = dict(good, **bad)
    with pytest.raises(PlannerError):
        planner.step(**args)
    again = planner.step(**good)
    np.testing.assert_array_equal(again.robot_acc_m_s2, first.acc_cmd_m_s2)
    assert isinstance(PlannerError("x"), ValueError)


def test_reset_forgets_the_remembered_acceleration() -> None:
    planner = Planner(config(scheme="explicit"), 2)
    args = (RobotState(np.zeros(2), np.zeros(2)),
            TargetState(np.ones(2), np.zeros(2), np.zeros(2)), Obstacles.empty(2), 0.0, DT)
    planner.step(*args)
    assert np.any(planner.step(*args).robot_acc_m_s2 != 0.0)
    planner.reset()
    np.testing.assert_array_equal(planner.step(*args).robot_acc_m_s2, np.zeros(2))


@pytest.mark.parametrize("name", ["khatib1986", "ge_cui2002"])
def test_baselines_are_selectable_and_reach_a_static_goal_region(name: str) -> None:
    cfg = config(model=name, vehicle={"max_speed_m_s": 5.0, "max_accel_m_s2": 3.0})
    planner = Planner(cfg, 2)
    q, v = np.zeros(2), np.zeros(2)
    g = TargetState(np.array([5.0, 0.0]), np.zeros(2), np.zeros(2))
    closest = 99.0
    for n in range(200):
        s = planner.step(RobotState(q, v), g, Obstacles.empty(2), n * DT, DT)
        q, v = q + s.vel_cmd_m_s * DT, s.vel_cmd_m_s
        closest = min(closest, float(np.linalg.norm(q - g.pos_m)))
    assert closest < 0.5


