"""The mock autopilot as ArduPilot Copter and Rover, over real UDP with pymavlink.

Tolerances: steady-state velocity within 0.05 m/s of the command; after GUID_TIMEOUT
(0.5 s here) the copter is stopped (|v| < 0.05 m/s) and still in GUIDED, the stop having
begun between GUID_TIMEOUT - 0.05 s and GUID_TIMEOUT + 0.6 s after the last setpoint.
The rover's heading settles within 2 degrees of atan2(vy, vx) and its speed within
0.05 m/s of |v|.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from autopilot_client import ApClient
from conftest import free_udp_port
from pymavlink import mavutil

from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = pytest.mark.integration

ACCEPTED, FAILED = 0, 4
COPTER = modes.ARDUCOPTER_MODES
ROVER = modes.ARDUROVER_MODES


FAST = {"multicopter": {"WPNAV_SPEED_UP": 500.0, "LAND_SPEED": 150.0},
        "rover": {"ACRO_TURN_RATE": 180.0, "ATC_ACCEL_MAX": 2.0}}


def _start(vehicle: str) -> tuple[MockAutopilot, ApClient]:
    port = free_udp_port()
    cfg = AutopilotConfig(dialect="ardupilot", vehicle=vehicle,  # type: ignore[arg-type]
                          links=[f"udpout://127.0.0.1:{port}"],
                          stream_rates_hz={"HEARTBEAT": 10.0},  # quicker mode checks
                          params={"GUID_TIMEOUT": 0.5, **FAST[vehicle]})
    ap = MockAutopilot(cfg).start()
    try:
        return ap, ApClient(port)
    except BaseException:
        ap.stop()
        raise


@pytest.fixture
def copter() -> Iterator[tuple[MockAutopilot, ApClient]]:
    ap, c = _start("multicopter")
    try:
        yield ap, c
        assert ap.running and ap.error is None  # no thread died during the test
    finally:
        c.close()
        ap.stop()


@pytest.fixture
def rover() -> Iterator[tuple[MockAutopilot, ApClient]]:
    ap, c = _start("rover")
    try:
        yield ap, c
        assert ap.running and ap.error is None  # no thread died during the test
    finally:
        c.close()
        ap.stop()


def _takeoff(c: ApClient, alt_m: float = 2.0) -> None:
    assert c.set_mode_ap(COPTER["GUIDED"]) == ACCEPTED
    assert c.arm() == ACCEPTED
    assert c.command(22, 0, 0, 0, 0, 0, 0, alt_m) == ACCEPTED
    c.wait("STATUSTEXT", lambda m: m.text == "Takeoff complete", timeout=10.0)
    assert -c.position().z == pytest.approx(alt_m, abs=0.1)


def test_copter_heartbeat_and_mavutil_mode_names(copter: tuple[MockAutopilot, ApClient]) -> None:
    _, c = copter
    hb = c.heartbeat
    assert hb.autopilot == modes.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    assert hb.base_mode & modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert c.conn.flightmode == "STABILIZE"
    for name in ("GUIDED", "LOITER", "BRAKE", "RTL", "LAND", "GUIDED"):
        assert c.set_mode_ap(COPTER[name]) == ACCEPTED
        hb = c.wait_mode(name)
        assert hb.custom_mode == COPTER[name]
        assert mavutil.mode_string_v10(hb) == name == c.conn.flightmode
    assert c.set_mode_ap(99) == FAILED  # ArduPilot refuses with FAILED


def test_copter_needs_takeoff_then_guided_velocity_moves(
        copter: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = copter
    assert c.arm() == ACCEPTED
    assert c.command(22, 0, 0, 0, 0, 0, 0, 2.0) == FAILED  # not in GUIDED
    assert c.set_mode_ap(COPTER["GUIDED"]) == ACCEPTED
    with c.stream((0.0, 0.0, -1.0)):  # climb on velocity alone: ArduCopter does not
        time.sleep(1.0)
        assert ap.truth().landed
    assert c.command(22, 0, 0, 0, 0, 0, 0, 2.0) == ACCEPTED
    c.wait("LOCAL_POSITION_NED", lambda m: -m.z >= 1.94, timeout=10.0)
    vel = (0.8, 0.6, 0.0)
    with c.stream(vel):
        time.sleep(2.0)
        pos = c.position()
    assert (pos.vx, pos.vy, pos.vz) == pytest.approx(vel, abs=0.05)
    assert c.conn.flightmode == "GUIDED"


def test_copter_stops_after_guid_timeout_and_stays_guided(
        copter: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = copter
    _takeoff(c)
    with c.stream((1.0, 0.0, 0.0)) as sent:
        time.sleep(2.0)
        assert c.position().vx == pytest.approx(1.0, abs=0.05)
    last_ap_s = sent["last_sent"] - (time.monotonic() - ap.now_s())  # on the autopilot clock
    fired_s, _, mode = _wait_event(ap, "guided_timeout")
    stop_delay = fired_s - last_ap_s
    assert mode == "GUIDED"
    assert 0.45 <= stop_delay <= 0.5 + 0.6, f"stop after {stop_delay:.3f} s"
    c.drain()
    pos = c.wait("LOCAL_POSITION_NED", lambda m: math.hypot(m.vx, m.vy) < 0.05, timeout=5.0)
    assert not ap.truth().landed
    assert c.mode_after_next_heartbeat() == "GUIDED"
    assert -pos.z == pytest.approx(2.0, abs=0.2)  # hovers (vz = 0 was commanded, not z)


def _wait_event(ap: MockAutopilot, kind: str, timeout: float = 5.0) -> tuple[float, str, str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for event in ap.failsafe_events():
            if event[1] == kind:
                return event
        time.sleep(0.01)
    raise AssertionError(f"no {kind} event within {timeout} s")


def test_copter_position_target_never_times_out(copter: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = copter
    _takeoff(c)
    c.setpoint(mask=modes.MASK_POSITION, pos=(3.0, -2.0, -4.0))  # one message only
    c.wait("LOCAL_POSITION_NED", lambda m: math.dist((m.x, m.y, m.z), (3.0, -2.0, -4.0)) < 0.1,
           timeout=20.0)
    assert ap.failsafe_events() == []


def test_copter_coarse_type_mask_ignores_a_whole_vector(
        copter: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = copter
    _takeoff(c)
    start = ap.truth().pos_ned_m
    # vx, vy given but vz ignored: ArduCopter ignores the whole velocity (PX4 would fly)
    mask = modes.MASK_VELOCITY | modes.TypeMask.IGNORE_VZ
    with c.stream((1.0, 1.0, 0.0), mask=mask):
        time.sleep(1.5)
        truth = ap.truth()
    assert np.linalg.norm(truth.pos_ned_m[:2] - start[:2]) < 0.1
    assert np.linalg.norm(truth.vel_ned_m_s[:2]) < 0.05


def test_copter_land_descends_and_disarms(copter: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = copter
    _takeoff(c, 1.0)
    assert c.set_mode_ap(COPTER["LAND"]) == ACCEPTED
    c.wait("HEARTBEAT", lambda m: not m.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED,
           timeout=10.0)
    assert ap.truth().landed
    assert c.arm() == FAILED  # LAND is not an armable mode


def test_rover_modes_and_heading_speed_guidance(rover: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = rover
    hb = c.heartbeat
    assert hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER
    assert c.conn.flightmode == "HOLD"
    assert c.set_mode_ap(ROVER["GUIDED"]) == ACCEPTED
    assert mavutil.mode_string_v10(c.wait_mode("GUIDED")) == "GUIDED"
    assert c.arm() == ACCEPTED
    vel = (-0.6, 0.8, 0.0)  # heading 126.87 deg, speed 1.0 m/s
    with c.stream(vel):
        time.sleep(2.5)  # 127 deg at 180 deg/s, then the speed loop
        truth = ap.truth()
    assert math.degrees(truth.yaw_rad) == pytest.approx(
        math.degrees(math.atan2(0.8, -0.6)), abs=2.0)
    assert np.linalg.norm(truth.vel_ned_m_s[:2]) == pytest.approx(1.0, abs=0.05)
    assert truth.pos_ned_m[2] == 0.0
    c.drain()
    c.wait("LOCAL_POSITION_NED", lambda m: math.hypot(m.vx, m.vy) < 0.05, timeout=5.0)
    assert sum("stopping" in t for t in c.statustexts) == 1  # GUID_TIMEOUT, once
    assert c.mode_after_next_heartbeat() == "GUIDED"


def test_rover_rejects_acceleration_setpoints(rover: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = rover
    assert c.set_mode_ap(ROVER["GUIDED"]) == ACCEPTED
    assert c.arm() == ACCEPTED
    with c.stream((1.0, 0.0, 0.0), mask=modes.MASK_VELOCITY_ACCEL, acc=(0.5, 0.0, 0.0)):
        c.wait("STATUSTEXT", lambda m: "accel" in m.text.lower())
        time.sleep(1.0)
        truth = ap.truth()
    assert np.allclose(truth.pos_ned_m, 0.0) and np.allclose(truth.vel_ned_m_s, 0.0)
