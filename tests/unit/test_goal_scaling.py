"""GNRON-free repulsion (``[planner.goal_scaling]``): hand-derived values, the implicit
solve with it, and the goal-behind-obstacle configurations closed loop.

Hand-derived state (2-D; the state of ``test_implicit.py``): robot at the origin with
v = (2, 1), R_rob = 1; a point obstacle at (3, 0), at rest; eta = (12, 15, 15), rho_0 = 4;
so s = 2, e_ro = (1, 0), v_ro = 2, v_perp = (0, 1). Goal at q_g = (-3, 0), v_g = (2, -3):
q - q_g = (3, 0), v - v_g = (0, 4). Factor with d0 = 5, n = 2, tau = 1: d = 5, r = 1,
f = 1/2, f'(d) = n r / (d (1 + r)^2) = 0.1, grad_q f = 0.1 (3, 0) / 5 = (0.06, 0),
grad_v f = 0.1 (0, 4) / 5 = (0, 0.08), G = (0.06, 0.08).

    U (19) = eta_1 (1/s - 1/rho_0) + eta_2 v_ro + eta_3 max(a_ro, 0) = 33 + 15 max(a_ro, 0)
    case 2 (a_obs = (3, 0), a = 0, a_ro = -3): U = 33, F_rep = (-3, 0) + (0, 5) + (-15, 0)
        = (-18, 5); F' = f F_rep - U G = (-9, 2.5) - (1.98, 2.64) = (-10.98, -0.14)
    case 1 (a_obs = (-3, 0), a = 0, a_ro = 3): U = 78, F_rep = (-18, 5) + F_q3 (0, 0)
        + F_a (-15, 0) = (-33, 5); F' = (-16.5, 2.5) - (4.68, 6.24) = (-21.18, -3.74)

The implicit balance with alpha = (2, 4, 6), m = 10, a_g = 0: F_att = (-12, 0) + (0, -32)
- 12 a. Case 2: 22 a = (-12 - 10.98, -32 - 0.14). Case 1: U(a) = 78 + 15 a_x, F_rep(a) =
(-33, 5 + 5 a_y), so 22.9 a_x = -33.18 and 19.5 a_y = -35.74 - 1.2 a_x.
"""

from __future__ import annotations

import numpy as np
import pytest

from apf_mav.core.goal_scaling import goal_factor, scaled_repulsion
from apf_mav.core.params import PlannerConfig, PlannerConfigError
from apf_mav.core.planner import Planner
from apf_mav.core.reach_config import GoalScalingConfig
from apf_mav.core.repulsion import RepulsionParams
from apf_mav.core.types import Obstacles, RobotState, TargetState

pytestmark = pytest.mark.unit

BIG = 1e6
GS = GoalScalingConfig(enabled=True, distance_m=5.0, exponent=2.0, velocity_time_s=1.0)
Q, V = np.zeros(2), np.array([2.0, 1.0])
Q_G, V_G = np.array([-3.0, 0.0]), np.array([2.0, -3.0])
REP = RepulsionParams(eta_1=12.0, eta_2=15.0, eta_3=15.0, rho_0=4.0)


def test_goal_factor_hand_values() -> None:
    gf = goal_factor(Q, V, Q_G, V_G, GS)
    assert gf.f == pytest.approx(0.5, abs=1e-15)
    np.testing.assert_allclose(gf.grad_q, [0.06, 0.0], atol=1e-15)
    np.testing.assert_allclose(gf.grad_v, [0.0, 0.08], atol=1e-15)
    at_goal = goal_factor(Q_G, V_G, Q_G, V_G, GS)
    assert at_goal.f == 0.0 and not at_goal.grad.any()
    # far away the factor is 1: the model's own repulsion
    assert goal_factor(Q + 1e6, V, Q_G, V_G, GS).f == pytest.approx(1.0, abs=1e-9)
    # a robot at the goal's position but not at its velocity keeps half its repulsion
    # at tau |v - v_g| = d0
    assert goal_factor(Q_G, V_G + np.array([5.0, 0.0]), Q_G, V_G, GS).f == pytest.approx(0.5)


@pytest.mark.parametrize(("a_obs", "expected"), [((3.0, 0.0), (-10.98, -0.14)),
                                                 ((-3.0, 0.0), (-21.18, -3.74))])
def test_scaled_yin_repulsion_hand_values(a_obs: tuple[float, float],
                                          expected: tuple[float, float]) -> None:
    f = scaled_repulsion(Q, V, np.zeros(2), np.array([[3.0, 0.0]]), np.zeros((1, 2)),
                         np.array([a_obs]), 1.0, REP, Q_G, V_G, GS)
    np.testing.assert_allclose(f, expected, rtol=0, atol=1e-12)


def hand_config(**scaling: object) -> PlannerConfig:
    return PlannerConfig.from_mapping({
        "yin2009": {"alpha_q": 2.0, "alpha_v": 4.0, "alpha_a": 6.0, "eta_1": 12.0,
                    "eta_2": 15.0, "eta_3": 15.0, "rho_0": 4.0},
        "goal_scaling": {"enabled": True, "distance_m": 5.0, "exponent": 2.0,
                         "velocity_time_s": 1.0, **scaling},
        "local_minimum": {"enabled": False}, "safety": {"mode": "off"},
        "vehicle": {"robot_radius_m": 1.0, "max_speed_m_s": BIG, "max_accel_m_s2": BIG}})


@pytest.mark.parametrize("a_obs", [(3.0, 0.0), (-3.0, 0.0)])
def test_implicit_solve_with_scaling_against_hand_values(a_obs: tuple[float, float]) -> None:
    planner = Planner(hand_config(), 2)
    obs = Obstacles(np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.array([a_obs]), np.zeros(1))
    s = planner.step(RobotState(Q, V), TargetState(Q_G, V_G, np.zeros(2)), obs, 0.0, 0.1)
    assert s.converged and s.repulsing == 1
    if a_obs[0] > 0.0:   # case 2
        want = np.array([-22.98, -32.14]) / 22.0
    else:                # case 1
        ax = -33.18 / 22.9
        want = np.array([ax, (-35.74 - 1.2 * ax) / 19.5])
    np.testing.assert_allclose(s.robot_acc_m_s2, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.force_n, 10.0 * s.robot_acc_m_s2, rtol=0, atol=1e-12)


def test_scaling_keys_are_range_checked() -> None:
    for bad, path in (({"distance_m": 0.0}, "distance_m"), ({"exponent": 0.5}, "exponent"),
                      ({"velocity_time_s": -1.0}, "velocity_time_s"),
                      ({"enabled": 1}, "enabled")):
        with pytest.raises(PlannerConfigError, match=f"planner.goal_scaling.{path}"):
            PlannerConfig.from_mapping({"goal_scaling": bad})
    with pytest.raises(PlannerConfigError, match=r"unknown key planner\.goal_scaling\.d0"):
        PlannerConfig.from_mapping({"goal_scaling": {"d0": 1.0}})
    assert PlannerConfig().goal_scaling.enabled is False


# -- the goal-behind-obstacle configurations, closed loop -----------------------------------


def settle(gap_m: float, lateral_m: float, polygon: bool, scaling: bool,
           model: str = "yin2009") -> tuple[float, float, float]:
    """A goal ``gap_m`` behind a still obstacle's surface (radius 1 at 7 m, or a square of
    circumradius 1), the robot starting 7 m in front; the benchmark's vehicle (mass 10,
    4 m/s, 4 m/s^2, R_rob 0.5), its tuned gains, the default monitor and the safety filter;
    25 s at dt = 0.1 (the kinematic process of the offline runner). Returns the final
    distance to the goal, the final speed and the smallest clearance."""
    preset = {"yin2009": "bench_tuned_yin2009", "ge_cui2002": "bench_tuned_ge_cui2002"}[model]
    cfg = PlannerConfig.from_mapping({
        "preset": preset, "goal_scaling": {"enabled": scaling},
        "vehicle": {"max_speed_m_s": 4.0, "max_accel_m_s2": 4.0, "robot_radius_m": 0.5}})
    planner, dt = Planner(cfg, 2), 0.1
    polys = (np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]),) if polygon else None
    obs = Obstacles(np.array([[7.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)),
                    np.array([1.0]), polys)
    goal = np.array([8.0 + gap_m, lateral_m])
    q, v, clear = np.zeros(2), np.zeros(2), np.inf
    for k in range(251):
        s = planner.step(RobotState(q, v), TargetState(goal, np.zeros(2), np.zeros(2)), obs,
                         k * dt, dt)
        clear = min(clear, s.min_clearance_m)
        q, v = q + s.vel_cmd_m_s * dt, s.vel_cmd_m_s
    return float(np.linalg.norm(goal - q)), float(np.linalg.norm(v)), clear


@pytest.mark.parametrize("polygon", [False, True])
@pytest.mark.parametrize(("gap_m", "lateral_m"), [(1.3, 0.0), (1.3, 0.3), (2.0, 0.0),
                                                  (2.5, 0.3)])
def test_a_goal_behind_an_obstacle_is_reached_with_scaling_and_not_without(
        gap_m: float, lateral_m: float, polygon: bool) -> None:
    dist, speed, clear = settle(gap_m, lateral_m, polygon, scaling=True)
    assert dist < 0.5 and speed < 0.5 and clear > 0.0   # the bench's capture, no contact
    dist_off, _, _ = settle(gap_m, lateral_m, polygon, scaling=False)
    assert dist_off > 0.6                                # held off: GNRON
