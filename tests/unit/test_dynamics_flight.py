"""Flight rules of the mock autopilot without a network (sitl/flight.py), on an explicit
clock, so the timings are exact: the failsafes fire on the first tick after the limit."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot_config import AutopilotConfig
from sitl.dynamics import VehicleState
from sitl.flight import FlightLogic
from sitl.params import MAV_PARAM_TYPE_INT32, ParamStore
from sitl.rules import ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED

pytestmark = pytest.mark.unit

DT = 0.02
NAN3 = np.full(3, math.nan)


def _logic(dialect: str = "px4", vehicle: str = "multicopter", **params: float) -> FlightLogic:
    cfg = AutopilotConfig(dialect=dialect, vehicle=vehicle,  # type: ignore[arg-type]
                          params=params)
    return FlightLogic(cfg, ParamStore(dialect, vehicle, cfg.params), VehicleState.at_rest())


class Clock:
    """Runs the logic at 50 Hz, sending a setpoint every ``period`` s while ``streaming``."""

    def __init__(self, logic: FlightLogic) -> None:
        self.logic, self.t = logic, 0.0

    def run(self, seconds: float, vel: tuple[float, float, float] | None = None,
            period: float = 0.05, mask: int = modes.MASK_VELOCITY) -> None:
        next_sp = self.t
        for _ in range(round(seconds / DT)):
            if vel is not None and self.t >= next_sp - 1e-9:
                assert self.logic.position_target(mask, modes.MAV_FRAME_LOCAL_NED, NAN3,
                                                  np.array(vel), np.zeros(3), 0.0,
                                                  self.t) is None
                next_sp += period
            self.t = round(self.t + DT, 9)
            self.logic.step(DT, self.t)


def test_px4_offboard_needs_only_a_setpoint_younger_than_com_of_loss_t() -> None:
    """offboardCheck.cpp: data_is_recent = now < timestamp + COM_OF_LOSS_T; no minimum
    streaming time (MAVSDK's canonical start: one setpoint, then the mode switch)."""
    lg = _logic(COM_OF_LOSS_T=0.5)
    assert lg.arm(True, False, 0.0) == ACCEPTED
    assert lg.set_mode("OFFBOARD", 0.0) == TEMPORARILY_REJECTED  # nothing received yet
    assert any("Offboard is currently not available" in t for _, t in lg.statustexts)
    assert lg.position_target(modes.MASK_VELOCITY_YAW, modes.MAV_FRAME_LOCAL_NED, NAN3,
                              np.zeros(3), NAN3, 0.0, 1.0) is None  # one setpoint at 1.0 s
    assert lg.set_mode("OFFBOARD", 1.0) == ACCEPTED  # at once
    late = _logic(COM_OF_LOSS_T=0.5)
    late.arm(True, False, 0.0)
    late.position_target(modes.MASK_VELOCITY, modes.MAV_FRAME_LOCAL_NED, NAN3, np.zeros(3),
                         NAN3, 0.0, 1.0)
    assert late.set_mode("OFFBOARD", 1.5) == TEMPORARILY_REJECTED  # 0.5 s old: not recent
    assert late.set_mode("OFFBOARD", 1.49) == ACCEPTED


@pytest.mark.parametrize(("action", "mode"), [(0, "POSCTL"), (3, "RTL"), (4, "LAND"),
                                              (5, "LOITER")])
def test_px4_offboard_loss_fires_on_the_first_tick_at_com_of_loss_t(action: int,
                                                                       mode: str) -> None:
    lg = _logic(COM_OF_LOSS_T=0.5, COM_OBL_RC_ACT=action)
    clk = Clock(lg)
    lg.arm(True, False, 0.0)
    clk.run(0.1, vel=(0.0, 0.0, -1.0))
    assert lg.set_mode("OFFBOARD", clk.t) == ACCEPTED
    clk.run(1.9, vel=(0.0, 0.0, -1.0))
    last = lg.last_setpoint_s
    assert last is not None
    clk.run(1.0)
    (when, kind, after), = lg.failsafe_events
    assert kind == "offboard_loss" and after == mode == lg.mode
    assert 0.5 - 1e-9 <= when - last < 0.5 + DT  # lost once now >= last + COM_OF_LOSS_T


def test_px4_loss_action_disarm() -> None:
    lg = _logic(COM_OF_LOSS_T=0.2, COM_OBL_RC_ACT=7)
    clk = Clock(lg)
    lg.arm(True, False, 0.0)
    clk.run(1.2, vel=(0.0, 0.0, 0.0))
    lg.set_mode("OFFBOARD", clk.t)
    clk.run(0.5)
    assert not lg.armed


def test_px4_preflight_auto_disarm_after_com_disarm_prflt() -> None:
    lg = _logic(COM_DISARM_PRFLT=1.0)
    clk = Clock(lg)
    lg.arm(True, False, 0.0)
    clk.run(0.98)
    assert lg.armed
    clk.run(0.06)
    assert not lg.armed


def test_px4_disarm_in_air_refused_unless_forced() -> None:
    lg = _logic()
    clk = Clock(lg)
    lg.arm(True, False, 0.0)
    assert lg.nav_takeoff(math.nan, clk.t) == ACCEPTED
    clk.run(1.0)
    assert not lg.landed()
    assert lg.arm(False, False, clk.t) == DENIED and lg.armed
    assert lg.arm(False, True, clk.t) == ACCEPTED and not lg.armed


def test_body_ned_setpoints_are_rotated_by_the_heading() -> None:
    lg = _logic()
    lg.state = VehicleState(np.array([0.0, 0.0, -5.0]), np.zeros(3), np.zeros(3),
                            yaw_rad=math.pi / 2)  # facing east
    assert lg.position_target(modes.MASK_VELOCITY, modes.MAV_FRAME_BODY_NED, NAN3,
                              np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.0, 0.0) is None
    assert lg.setpoint is not None
    np.testing.assert_allclose(lg.setpoint.vel_ned_m_s, [0.0, 1.0, 0.0], atol=1e-12)


def test_unsupported_frames_and_force_with_acceleration_are_dropped() -> None:
    lg = _logic()
    why = lg.position_target(modes.MASK_VELOCITY, 5, NAN3, np.ones(3), np.zeros(3), 0.0, 0.0)
    assert why is not None and "frame 5" in why
    force_acc = modes.MASK_VELOCITY_ACCEL | modes.TypeMask.FORCE
    why = lg.position_target(force_acc, 1, NAN3, np.ones(3), np.ones(3), 0.0, 0.0)
    assert why is not None and "FORCE" in why
    assert lg.setpoint is None and lg.last_setpoint_s is None  # not counted as a stream
    assert lg.setpoints_rejected == 2


def test_ardupilot_copter_takeoff_rules_and_guid_timeout() -> None:
    lg = _logic("ardupilot", GUID_TIMEOUT=1.0)
    clk = Clock(lg)
    assert lg.set_mode("GUIDED", 0.0) == ACCEPTED
    assert lg.nav_takeoff(2.0, 0.0) == FAILED  # disarmed
    lg.arm(True, False, 0.0)
    clk.run(1.0, vel=(0.0, 0.0, -1.0))
    assert lg.landed()  # velocity does not take an ArduCopter off
    assert lg.nav_takeoff(2.0, clk.t) == ACCEPTED
    clk.run(5.0)
    assert -lg.state.pos_ned_m[2] == pytest.approx(2.0, abs=0.06)
    clk.run(1.0, vel=(1.0, 0.0, 0.0))
    last = lg.last_setpoint_s
    assert last is not None
    clk.run(3.0)
    (when, kind, mode), = lg.failsafe_events
    assert kind == "guided_timeout" and mode == "GUIDED" == lg.mode
    assert 1.0 < when - last <= 1.0 + DT + 1e-9
    assert np.linalg.norm(lg.state.vel_ned_m_s) < 0.01


def test_ardupilot_copter_coarse_mask_vs_px4_per_axis() -> None:
    mask = modes.MASK_VELOCITY | modes.TypeMask.IGNORE_VZ
    for dialect, expect_vel in (("px4", [1.0, 2.0, math.nan]),
                                ("ardupilot", [math.nan] * 3)):
        lg = _logic(dialect)
        if dialect == "ardupilot":
            lg.set_mode("GUIDED", 0.0)
        why = lg.position_target(mask, 1, NAN3, np.array([1.0, 2.0, 3.0]), np.zeros(3), 0.0,
                                 0.0)
        if dialect == "px4":
            assert why is None and lg.setpoint is not None
            np.testing.assert_array_equal(lg.setpoint.vel_ned_m_s, expect_vel)
        else:
            assert why is not None and "ignored" in why


def test_ardupilot_rover_rejects_acceleration_and_says_so() -> None:
    lg = _logic("ardupilot", "rover")
    lg.set_mode("GUIDED", 0.0)
    why = lg.position_target(modes.MASK_VELOCITY_ACCEL, 1, NAN3, np.ones(3), np.ones(3), 0.0,
                             0.0)
    assert why is not None and "acceleration" in why
    assert any("accel" in text for _, text in lg.statustexts)
    assert lg.setpoint is None


def test_px4_int_parameters_travel_bytewise_ardupilot_cast() -> None:
    px4 = ParamStore("px4", "multicopter")
    wire, ptype = px4.encode("COM_OBL_RC_ACT")
    assert ptype == MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 0
    five = struct.unpack("<f", struct.pack("<i", 5))[0]
    assert px4.decode("COM_OBL_RC_ACT", five, MAV_PARAM_TYPE_INT32) == 5.0
    ap = ParamStore("ardupilot", "multicopter")
    assert ap.encode("DISARM_DELAY") == (10.0, MAV_PARAM_TYPE_INT32)
    with pytest.raises(ValueError, match=r"GUID_TIMEOUT: 9 s outside \[0.1, 5\]"):
        ap.set("GUID_TIMEOUT", 9.0)
    with pytest.raises(ValueError, match="unknown parameter 'NOPE'"):
        ap.get("NOPE")


def test_px4_rtl_climbs_returns_lands_and_disarms() -> None:
    lg = _logic(RTL_RETURN_ALT=8.0, MPC_LAND_SPEED=2.0)
    lg.state = VehicleState(np.array([20.0, -10.0, -3.0]), np.zeros(3), np.zeros(3))
    lg.arm(True, False, 0.0)
    lg.took_off = True
    clk = Clock(lg)
    assert lg.nav_rtl(0.0) == ACCEPTED
    clk.run(3.0)
    assert -lg.state.pos_ned_m[2] > 6.0  # climbed first
    assert np.hypot(*lg.state.pos_ned_m[:2]) > 20.0  # ... before going home
    clk.run(60.0)
    assert np.hypot(*lg.state.pos_ned_m[:2]) < 0.5
    assert lg.landed() and not lg.armed  # landed at home, COM_DISARM_LAND


@pytest.mark.parametrize(("dialect", "mode"), [("px4", "LOITER"), ("ardupilot", "BRAKE"),
                                               ("ardupilot", "LOITER")])
def test_hold_modes_stop_and_hold_position_in_the_air(dialect: str, mode: str) -> None:
    lg = _logic(dialect)
    lg.state = VehicleState(np.array([0.0, 0.0, -5.0]), np.array([2.0, 0.0, 0.0]), np.zeros(3))
    lg.arm(True, False, 0.0)
    lg.took_off = True
    assert lg.set_mode(mode, 0.0) == ACCEPTED
    Clock(lg).run(8.0)
    assert np.linalg.norm(lg.state.vel_ned_m_s) < 0.02
    assert lg.state.pos_ned_m[2] == pytest.approx(-5.0, abs=0.05)
    assert lg.state.pos_ned_m[0] < 1.5  # braked near where the mode was entered
    assert lg.armed and not lg.landed()


def test_px4_rover_uses_only_vx_vy() -> None:
    lg = _logic("px4", "rover")
    clk = Clock(lg)
    lg.arm(True, False, 0.0)
    clk.run(1.2, vel=(1.0, 0.0, -3.0), mask=modes.MASK_VELOCITY_ACCEL)
    assert lg.set_mode("OFFBOARD", clk.t) == ACCEPTED
    clk.run(4.0, vel=(1.0, 0.0, -3.0), mask=modes.MASK_VELOCITY_ACCEL)
    assert lg.setpoint is not None and np.all(np.isnan(lg.setpoint.acc_ned_m_s2))
    np.testing.assert_allclose(lg.state.vel_ned_m_s, [1.0, 0.0, 0.0], atol=0.02)
    assert lg.state.pos_ned_m[2] == 0.0


def test_frames_per_dialect_px4_drops_offset_frames_ardupilot_takes_them() -> None:
    px4 = _logic()
    why = px4.position_target(modes.MASK_POSITION, modes.MAV_FRAME_LOCAL_OFFSET_NED,
                              np.ones(3), NAN3, NAN3, 0.0, 0.0)
    assert why is not None and "frame 7" in why
    ap = _logic("ardupilot")
    ap.set_mode("GUIDED", 0.0)
    ap.state = VehicleState(np.array([5.0, 5.0, -2.0]), np.zeros(3), np.zeros(3),
                            yaw_rad=math.pi)  # facing south
    assert ap.position_target(modes.MASK_POSITION, modes.MAV_FRAME_LOCAL_OFFSET_NED,
                              np.array([1.0, 2.0, -1.0]), NAN3, NAN3, 0.0, 0.0) is None
    assert ap.setpoint is not None
    np.testing.assert_allclose(ap.setpoint.pos_ned_m, [6.0, 7.0, -3.0])
    assert ap.position_target(modes.MASK_POSITION, modes.MAV_FRAME_BODY_OFFSET_NED,
                              np.array([1.0, 0.0, 0.0]), NAN3, NAN3, 0.0, 0.0) is None
    np.testing.assert_allclose(ap.setpoint.pos_ned_m, [4.0, 5.0, -2.0], atol=1e-12)


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_a_multicopter_started_in_the_air_is_armed_and_holds(dialect: str) -> None:
    cfg = AutopilotConfig(dialect=dialect)  # type: ignore[arg-type]
    lg = FlightLogic(cfg, ParamStore(dialect, "multicopter"),
                     VehicleState.at_rest((3.0, 4.0, -10.0)))
    assert lg.armed and lg.mode == "LOITER" and not lg.landed()
    Clock(lg).run(3.0)
    np.testing.assert_allclose(lg.state.pos_ned_m, [3.0, 4.0, -10.0], atol=1e-9)
    rover = FlightLogic(AutopilotConfig(vehicle="rover"), ParamStore("px4", "rover"),
                        VehicleState.at_rest((3.0, 4.0, -10.0)))
    assert rover.state.pos_ned_m[2] == 0.0 and not rover.armed


def test_wind_gusts_are_deterministic_for_a_seed() -> None:
    cfg = AutopilotConfig.model_validate({"dynamics": {"wind": {"enabled": True,
                                                                "gust_std_m_s": 0.5}}})

    def hover(seed: int) -> np.ndarray:
        lg = FlightLogic(cfg, ParamStore("px4", "multicopter"),
                         VehicleState.at_rest((0.0, 0.0, -10.0)), seed=seed)
        Clock(lg).run(5.0)
        return lg.state.pos_ned_m

    a, b, c = hover(1), hover(1), hover(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 0.0 < np.linalg.norm(a - [0.0, 0.0, -10.0]) < 3.0  # pushed, but held nearby


def test_setpoint_counters_flag_nan_in_used_fields() -> None:
    lg = _logic()
    ok = lg.position_target(modes.MASK_VELOCITY, 1, NAN3, np.array([1.0, 0.0, 0.0]),
                            NAN3, math.nan, 0.0)  # NaN only in ignored fields: clean
    assert ok is None and lg.setpoints_with_nan == 0
    lg.position_target(modes.MASK_VELOCITY, 1, NAN3, np.array([math.nan, 0.0, 0.0]),
                       NAN3, 0.0, 0.1)
    assert lg.setpoints_with_nan == 1 and lg.setpoints_accepted == 2
    lg.position_target(modes.MASK_VELOCITY, 1, NAN3, np.array([math.inf, 0.0, 0.0]),
                       NAN3, 0.0, 0.2)
    assert lg.setpoints_rejected == 1 and lg.last_reject_reason is not None


def test_the_removed_stream_time_key_is_ignored_with_a_warning(
        caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("WARNING"):
        cfg = AutopilotConfig.model_validate({"offboard_stream_required_s": 1.0})
    assert "offboard_stream_required_s is no longer used" in caplog.text
    lg = FlightLogic(cfg, ParamStore("px4", "multicopter"), VehicleState.at_rest())
    lg.arm(True, False, 0.0)
    lg.position_target(modes.MASK_VELOCITY, modes.MAV_FRAME_LOCAL_NED, NAN3, np.zeros(3),
                       NAN3, 0.0, 0.0)
    assert lg.set_mode("OFFBOARD", 0.0) == ACCEPTED  # no streaming time asked
