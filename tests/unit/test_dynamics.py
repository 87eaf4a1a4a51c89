"""Mock-autopilot dynamics against closed forms (sitl/dynamics.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import dynamics as dyn
from sitl.dynamics import MotionCommand, VehicleState
from sitl.params import VehicleLimits
from sitl.vehicle_loops import FirstOrderLoop

pytestmark = pytest.mark.unit

TAU = 0.3
DT = 0.02
WIDE = VehicleLimits(max_speed_xy_m_s=50.0, max_speed_up_m_s=50.0, max_speed_down_m_s=50.0,
                     max_accel_xy_m_s2=1e6, max_accel_up_m_s2=1e6, max_accel_down_m_s2=1e6,
                     takeoff_speed_m_s=1.0, land_speed_m_s=0.5,
                     max_turn_rate_rad_s=math.radians(90.0), rtl_alt_m=10.0)


def _fly(state: VehicleState, cmd: MotionCommand, seconds: float,
         limits: VehicleLimits = WIDE, armed: bool = True) -> VehicleState:
    for _ in range(round(seconds / DT)):
        state = dyn.step_multicopter(state, cmd, DT, FirstOrderLoop(TAU), limits, armed)
    return state


def _airborne(vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(np.array([0.0, 0.0, -10.0]), np.array(vel, dtype=float), np.zeros(3))


@pytest.mark.parametrize("t", [0.1, 0.3, 1.0, 2.5])
def test_velocity_loop_is_the_first_order_closed_form(t: float) -> None:
    v0, vc = np.array([0.5, -1.0, 0.2]), np.array([2.0, 1.0, -0.5])
    s = _fly(_airborne(tuple(v0)), MotionCommand(vc, np.zeros(3)), t)
    decay = math.exp(-t / TAU)
    v_expected = vc + (v0 - vc) * decay  # v(t) = v_c + (v0 - v_c) e^{-t/tau}
    x_expected = np.array([0.0, 0.0, -10.0]) + vc * t + (v0 - vc) * TAU * (1 - decay)
    np.testing.assert_allclose(s.vel_ned_m_s, v_expected, atol=1e-9)
    np.testing.assert_allclose(s.pos_ned_m, x_expected, atol=1e-9)


def test_acceleration_limit_gives_a_constant_acceleration_ramp() -> None:
    lim = _with(WIDE, max_accel_xy_m_s2=2.0)
    s = _fly(_airborne(), MotionCommand(np.array([10.0, 0.0, 0.0]), np.zeros(3)), 1.0, lim)
    # |a| = 2 m/s^2 for the whole second: v = a t, x = a t^2 / 2 (far from v_cmd)
    assert s.vel_ned_m_s[0] == pytest.approx(2.0, abs=1e-9)
    assert s.pos_ned_m[0] == pytest.approx(1.0, abs=1e-9)
    assert s.acc_ned_m_s2[0] == pytest.approx(2.0, abs=1e-9)


def _with(lim: VehicleLimits, **changes: float) -> VehicleLimits:
    fields = {f: getattr(lim, f) for f in VehicleLimits.__dataclass_fields__}
    fields.update(changes)
    return VehicleLimits(**fields)


def test_horizontal_acceleration_limit_is_on_the_norm() -> None:
    lim = _with(WIDE, max_accel_xy_m_s2=1.0)
    cmd = MotionCommand(np.array([10.0, 10.0, 0.0]), np.zeros(3))
    s = dyn.step_multicopter(_airborne(), cmd, DT, FirstOrderLoop(TAU), lim, True)
    assert np.linalg.norm(s.acc_ned_m_s2[:2]) == pytest.approx(1.0)
    assert s.acc_ned_m_s2[0] == pytest.approx(s.acc_ned_m_s2[1])


def test_speed_limits_clip_the_command() -> None:
    lim = _with(WIDE, max_speed_xy_m_s=3.0, max_speed_up_m_s=1.0, max_speed_down_m_s=0.5)
    s = _fly(_airborne(), MotionCommand(np.array([6.0, 8.0, -4.0]), np.zeros(3)), 5.0, lim)
    np.testing.assert_allclose(s.vel_ned_m_s, [1.8, 2.4, -1.0], atol=1e-6)
    s = _fly(_airborne(), MotionCommand(np.array([0.0, 0.0, 4.0]), np.zeros(3)), 5.0, lim)
    assert s.vel_ned_m_s[2] == pytest.approx(0.5, abs=1e-6)


def test_acceleration_feed_forward_shifts_the_steady_state_by_tau_a() -> None:
    a_ff = np.array([1.0, 0.0, 0.0])
    s = _fly(_airborne(), MotionCommand(np.array([1.0, 0.0, 0.0]), a_ff), 5.0)
    # dv/dt = (v_c + tau a_ff - v) / tau -> v_inf = v_c + tau a_ff
    assert s.vel_ned_m_s[0] == pytest.approx(1.0 + TAU * 1.0, abs=1e-6)
    # and it accelerates at exactly a_ff more at the start than without it
    s0 = dyn.step_multicopter(_airborne(), MotionCommand(np.zeros(3), a_ff), 1e-4,
                              FirstOrderLoop(TAU), WIDE, True)
    assert s0.acc_ned_m_s2[0] == pytest.approx(1.0, rel=1e-3)


def test_ground_contact_and_landed_state() -> None:
    ground = VehicleState.at_rest()
    assert ground.on_ground
    # a descent command on the ground keeps it there, horizontal commands do not slide it
    s = _fly(ground, MotionCommand(np.array([1.0, 0.0, 1.0]), np.zeros(3)), 1.0)
    assert s.on_ground and np.allclose(s.pos_ned_m, 0.0) and np.allclose(s.vel_ned_m_s, 0.0)
    # a climb command lifts off (PX4 offboard velocity)
    s = _fly(ground, MotionCommand(np.array([0.0, 0.0, -1.0]), np.zeros(3)), 1.0)
    assert not s.on_ground and s.pos_ned_m[2] < -0.5
    # descending into the ground stops at z = 0 with no downward speed
    s = _fly(VehicleState(np.array([0.0, 0.0, -0.1]), np.array([0.0, 0.0, 1.0]), np.zeros(3)),
             MotionCommand(np.array([0.0, 0.0, 1.0]), np.zeros(3)), 1.0)
    assert s.pos_ned_m[2] == 0.0 and s.vel_ned_m_s[2] == 0.0 and s.on_ground


def test_disarmed_in_the_air_falls_at_g() -> None:
    s = _fly(_airborne(), MotionCommand.stop(), 0.5, armed=False)
    assert s.vel_ned_m_s[2] == pytest.approx(dyn.GRAVITY_M_S2 * 0.5)
    assert s.pos_ned_m[2] == pytest.approx(-10.0 + 0.5 * dyn.GRAVITY_M_S2 * 0.25)


def test_rover_heading_speed_turns_at_the_rate_limit_then_drives() -> None:
    lim = _with(WIDE, max_speed_xy_m_s=2.0, max_accel_xy_m_s2=1e6)
    state = VehicleState.at_rest()
    cmd = MotionCommand(np.array([0.0, 1.5, 5.0]), np.zeros(3))  # east, z ignored
    for _ in range(25):  # 0.5 s at 90 deg/s: 45 deg
        state = dyn.step_rover_heading_speed(state, cmd, DT, TAU, lim, True)
    assert math.degrees(state.yaw_rad) == pytest.approx(45.0, abs=1e-6)
    for _ in range(200):
        state = dyn.step_rover_heading_speed(state, cmd, DT, TAU, lim, True)
    assert math.degrees(state.yaw_rad) == pytest.approx(90.0, abs=1e-6)
    np.testing.assert_allclose(state.vel_ned_m_s, [0.0, 1.5, 0.0], atol=1e-4)
    assert state.pos_ned_m[2] == 0.0


def test_rover_holonomic_follows_the_2d_closed_form() -> None:
    state = VehicleState.at_rest()
    cmd = MotionCommand(np.array([1.0, -2.0, 3.0]), np.zeros(3))
    for _ in range(50):
        state = dyn.step_rover_holonomic(state, cmd, DT, TAU, WIDE, True)
    decay = math.exp(-1.0 / TAU)
    np.testing.assert_allclose(state.vel_ned_m_s, [1 - decay, -2 * (1 - decay), 0.0],
                               atol=1e-9)
    assert state.yaw_rad == pytest.approx(math.atan2(-2.0, 1.0))


def test_sqrt_controller_is_linear_near_and_stoppable_far() -> None:
    k, a = 1.0, 2.0
    assert dyn.sqrt_controller_speed(0.5, k, a) == pytest.approx(0.5)
    d = 10.0
    v = dyn.sqrt_controller_speed(d, k, a)
    assert v == pytest.approx(math.sqrt(2 * a * (d - a / 2)))
    # continuous at the switch point d = a / k^2
    assert dyn.sqrt_controller_speed(a - 1e-9, k, a) == pytest.approx(
        dyn.sqrt_controller_speed(a + 1e-9, k, a), abs=1e-6)


def test_gusts_are_seeded_and_have_the_stationary_std() -> None:
    g1, g2 = dyn.GustProcess(0.5, 2.0, seed=7), dyn.GustProcess(0.5, 2.0, seed=7)
    w1 = np.array([g1.step(0.1) for _ in range(20_000)])
    w2 = np.array([g2.step(0.1) for _ in range(20_000)])
    np.testing.assert_array_equal(w1, w2)
    assert w1[2000:].std(axis=0) == pytest.approx([0.5] * 3, rel=0.1)
    g3 = dyn.GustProcess(0.5, 2.0, seed=8)
    assert not np.array_equal(w1[:10], np.array([g3.step(0.1) for _ in range(10)]))


def test_vec3_refuses_wrong_shapes_and_nan() -> None:
    with pytest.raises(ValueError, match="3 components"):
        dyn.vec3([1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        dyn.vec3([1.0, math.nan, 0.0])


def test_multicopter_yaw_turns_the_short_way_at_the_rate_limit() -> None:
    start = VehicleState(np.array([0.0, 0.0, -10.0]), np.zeros(3), np.zeros(3),
                         yaw_rad=math.radians(170.0))
    cmd = MotionCommand(np.zeros(3), np.zeros(3), yaw_rad=math.radians(-170.0))
    s = dyn.step_multicopter(start, cmd, 0.05, FirstOrderLoop(TAU), WIDE, True)  # 90 deg/s * 0.05 s
    assert math.degrees(s.yaw_rad) == pytest.approx(174.5)
    s = _fly(start, cmd, 1.0)
    assert math.degrees(s.yaw_rad) == pytest.approx(-170.0)
