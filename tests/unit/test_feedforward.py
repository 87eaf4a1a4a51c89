"""The goal's acceleration fed forward through the mass (``[planner.scheme]
goal_accel_feedforward``): closed-form steady states, the damping analysis kept, and
accelerating goals captured.

Without obstacles, i = j = k = 2, e = q_g - q, the force is F = 2 alpha_q e + 2 alpha_v e'
+ 2 alpha_a (a_g - a) (+ m a_g with the feed-forward), the robot m a = F. In continuous
time ``(m + 2 alpha_a) e'' + 2 alpha_v e' + 2 alpha_q e = m a_g`` without it (the paper's
lag ``m a_g / (2 alpha_q)`` for a constant a_g) and ``= 0`` with it (no lag; the same
homogeneous equation, so the same damping eps_cl and frequency omega_cl).

The discrete process of the runner (v' = v + a dt, q' = q + v' dt; either scheme, a
constant a_g): in the steady state the robot's acceleration is a_g, so from the position
update the velocity error is e' = a_g dt / 2 (the interval's mean velocity is the goal's),
and the balance gives

    without:  2 alpha_q e = (m - alpha_v dt) a_g     (-> the paper's lag as dt -> 0)
    with:     2 alpha_q e = -alpha_v dt a_g          (-> 0 as dt -> 0)
"""

from __future__ import annotations

import numpy as np
import pytest

from apf_mav.core.params import PlannerConfig
from apf_mav.core.planner import Planner
from apf_mav.core.types import Obstacles, RobotState, TargetState

pytestmark = pytest.mark.unit

M = 10.0
BIG = 1e6
AQ, AV, AA = 3.0, 5.0, 4.0          # the paper's Fig. 12 gains (explicit is stable: 0.8 < 1)


def config(ff: bool, scheme: str = "implicit", limits: float = BIG,
           **extra: object) -> PlannerConfig:
    return PlannerConfig.from_mapping({
        "preset": "paper_fig12", "scheme": {"acceleration": scheme,
                                            "goal_accel_feedforward": ff},
        "vehicle": {"max_speed_m_s": limits, "max_accel_m_s2": limits},
        "local_minimum": {"enabled": False}, **extra})


def fly(cfg: PlannerConfig, goal_at, dt: float, t_end: float,
        q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The kinematic closed loop; rows (t, e_x, e_y, ev_x, ev_y) of the goal's error at the
    start of every interval (position and velocity)."""
    planner = Planner(cfg, 2)
    q = np.zeros(2) if q0 is None else q0.copy()
    v = np.zeros(2)
    rows = []
    for k in range(round(t_end / dt) + 1):
        t = k * dt
        gp, gv, ga = goal_at(t)
        rows.append((t, *(gp - q), *(gv - v)))
        s = planner.step(RobotState(q, v), TargetState(gp, gv, ga), Obstacles.empty(2), t, dt)
        q, v = q + s.vel_cmd_m_s * dt, s.vel_cmd_m_s
    out = np.asarray(rows)
    return out[:, 0], out[:, 1:]


def constant_accel(a_g: np.ndarray, p0: np.ndarray, v0: np.ndarray):
    return lambda t: (p0 + v0 * t + 0.5 * a_g * t * t, v0 + a_g * t, a_g)


A_G = np.array([0.4, -0.2])          # the paper's goal acceleration


@pytest.mark.parametrize("scheme", ["implicit", "explicit"])
@pytest.mark.parametrize("dt", [0.1, 0.3])
@pytest.mark.parametrize("ff", [False, True])
def test_constant_goal_acceleration_steady_state_is_the_closed_form(
        scheme: str, dt: float, ff: bool) -> None:
    _, err = fly(config(ff, scheme), constant_accel(A_G, np.array([10.0, 27.5]),
                                                    np.array([0.4, -0.4])), dt, 200.0)
    want = (-AV * dt if ff else M - AV * dt) * A_G / (2.0 * AQ)
    np.testing.assert_allclose(err[-1, :2], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(err[-1, 2:], A_G * dt / 2.0, rtol=0, atol=1e-9)


def test_the_lag_without_is_the_papers_and_vanishes_with_the_feedforward() -> None:
    """dt -> 0: the paper's lag m |a_g| / (2 alpha_q) = 0.745 m, and no lag with it."""
    dt = 0.01
    goal = constant_accel(A_G, np.zeros(2), np.zeros(2))
    lag = M * float(np.linalg.norm(A_G)) / (2.0 * AQ)
    _, off = fly(config(False), goal, dt, 60.0)
    _, on = fly(config(True), goal, dt, 60.0)
    assert float(np.linalg.norm(off[-1, :2])) == pytest.approx(lag, rel=0.01)
    assert float(np.linalg.norm(on[-1, :2])) < 0.01 * lag


def test_the_error_dynamics_are_the_regulation_ones() -> None:
    """With the feed-forward, e - e_ss for a constant-acceleration goal follows exactly the
    regulation of a goal at rest from the same offset (implicit scheme: the state is
    (e, e')): the damping analysis (docs/paper_reproduction.md) is unchanged. (The
    explicit scheme's third state, the remembered a - a_g, starts at -a_g, not 0: its
    steady state is the closed form above.)"""
    scheme = "implicit"
    dt = 0.3
    e_ss = -AV * dt * A_G / (2.0 * AQ)
    ev_ss = A_G * dt / 2.0
    p0, v0 = np.array([10.0, 27.5]), np.array([0.4, -0.4])
    _, err = fly(config(True, scheme), constant_accel(A_G, p0, v0), dt, 30.0)
    planner = Planner(config(True, scheme), 2)
    q, v = -(p0 - e_ss), -(v0 - ev_ss)          # the error (p0 - e_ss, v0 - ev_ss) at rest
    still = TargetState(np.zeros(2), np.zeros(2), np.zeros(2))
    for k in range(err.shape[0]):
        np.testing.assert_allclose(err[k, :2] - e_ss, -q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(err[k, 2:] - ev_ss, -v, rtol=0, atol=1e-9)
        s = planner.step(RobotState(q, v), still, Obstacles.empty(2), k * dt, dt)
        q, v = q + s.vel_cmd_m_s * dt, s.vel_cmd_m_s


def test_paper_preset_keeps_the_papers_field() -> None:
    cfg = PlannerConfig.from_mapping({"preset": "paper_fig12"})
    assert cfg.scheme.goal_accel_feedforward is False
    assert cfg.goal_scaling.enabled is False and cfg.subgoal.enabled is False


# -- accelerating goals captured -------------------------------------------------------------


def captured_from(err: np.ndarray, t: np.ndarray, radius: float = 0.5,
                  speed: float = 0.5) -> float | None:
    """The benchmark's capture (apf_mav.outcome): inside both bounds from then to the end."""
    ok = (np.linalg.norm(err[:, :2], axis=1) < radius) & (np.linalg.norm(err[:, 2:], axis=1)
                                                          < speed)
    if not ok[-1]:
        return None
    last_out = np.flatnonzero(~ok)
    return float(t[last_out[-1] + 1]) if last_out.size else float(t[0])


def circling(radius: float, speed: float):
    w = speed / radius

    def at(t: float):
        c, s = np.cos(w * t), np.sin(w * t)
        return (np.array([8.0 + radius * c, radius * s]), speed * np.array([-s, c]),
                -speed * w * np.array([c, s]))
    return at


def weaving(a_lat: float, half_s: float, drift: float):
    """Drift along x at ``drift`` m/s, lateral acceleration +-a_lat switched every
    ``half_s`` (the benchmark's weave family): the lateral speed a triangle wave between
    -+a_lat half_s / 2, each half period with no net lateral displacement."""
    def at(t: float):
        k, tau = int(t // half_s), t % half_s
        sign = 1.0 if k % 2 == 0 else -1.0
        y = sign * a_lat * (0.5 * tau * tau - 0.5 * half_s * tau)
        return (np.array([6.0 + drift * t, y]),
                np.array([drift, sign * a_lat * (tau - 0.5 * half_s)]),
                np.array([0.0, sign * a_lat]))
    return at


@pytest.mark.parametrize(("name", "goal"), [("circle 1 m/s^2", circling(4.0, 2.0)),
                                            ("circle 0.5 m/s^2", circling(8.0, 2.0)),
                                            ("weave 1.2 m/s^2", weaving(1.2, 3.0, 0.8)),
                                            ("weave 0.8 m/s^2", weaving(0.8, 3.0, 0.5))])
def test_weaving_and_circling_goals_are_captured_with_the_feedforward(name: str,
                                                                      goal) -> None:
    """The benchmark's vehicle (4 m/s, 4 m/s^2) and capture (0.5 m, 0.5 m/s), the paper's
    gains, the safety filter on (nothing to avoid): captured and held with the
    feed-forward (within 0.12 m); without it the lag (about m |a_g| / (2 alpha_q), 0.8-1.7 m
    for a steady a_g; 0.6-0.9 m on these weaves) keeps it out."""
    t, on = fly(config(True, limits=4.0), goal, 0.1, 25.0)
    t_cap = captured_from(on, t)
    assert t_cap is not None and t_cap < 20.0, name
    _, off = fly(config(False, limits=4.0), goal, 0.1, 25.0)
    assert captured_from(off, t) is None, name
