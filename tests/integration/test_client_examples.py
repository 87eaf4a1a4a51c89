"""Clients as their own projects show them fly the mock unchanged, over real UDP.

- MAVSDK's canonical C++ examples (examples/takeoff_and_land/takeoff_and_land.cpp,
  examples/offboard/offboard.cpp: ``offb_ctrl_ned`` and ``offb_ctrl_body``), written with
  the native ``mavsdk`` 4.x Python binding call for call. Adapted only in the connection
  URL (the mock's ``udpout`` link sends to the port MAVSDK listens on, as PX4 SITL sends
  to 14540), timeouts on the examples' open-ended waits, and every ``sleep_for`` scaled
  by ``TIME_SCALE`` to keep the suite short. Note the offboard example's start: one
  ``set_velocity_ned`` (or ``set_velocity_body``), then ``offboard.start()``, no wait.
- pymavlink's usual ground-station loop (``mavutil.mavlink_connection``,
  ``wait_heartbeat``, ``set_mode``, ``arducopter_arm``, ``motors_armed_wait``, COMMAND_LONG
  takeoff, a velocity stream with a 1 Hz GCS heartbeat, LAND, ``motors_disarmed_wait``)
  against the ArduCopter rules.

The mock runs its default parameters and the autopilots' own velocity loops
(``dynamics.model = "autopilot"``).
Assertions are outcomes of the commands: altitudes reached (the takeoff altitude within
0.15 m), climbs and turns in the direction and of the size commanded (within the stated
lag allowances), landed and disarmed at the end.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import mavsdk
import pytest
from conftest import free_udp_port
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.plugins.telemetry import LandedState, Telemetry

from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

TIME_SCALE = 0.3   # every example sleep_for(s) becomes s * TIME_SCALE
WAIT_S = 30.0      # timeout on the examples' open-ended waits ("while in_air", ...)


def sleep_for(seconds: float) -> None:
    time.sleep(seconds * TIME_SCALE)  # the example's own pacing, not a synchronisation


def _until(pred: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def px4_and_url() -> Iterator[tuple[MockAutopilot, str]]:
    port = free_udp_port()
    ap = MockAutopilot(AutopilotConfig.model_validate({
        "links": [f"udpout://127.0.0.1:{port}"], "dynamics": {"model": "autopilot"}})).start()
    try:
        yield ap, f"udpin://0.0.0.0:{port}"
        assert ap.running and ap.error is None
    finally:
        ap.stop()


@pytest.fixture
def sdk() -> Iterator[Callable[[mavsdk.ComponentType], Any]]:
    made: list[Any] = []

    def make(kind: mavsdk.ComponentType) -> Any:
        m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(kind))
        made.append(m)
        return m

    try:
        yield make
    finally:
        for m in made:
            m.destroy()


def test_mavsdk_takeoff_and_land_example(px4_and_url: tuple[MockAutopilot, str],
                                         sdk: Callable[[mavsdk.ComponentType], Any]) -> None:
    ap, url = px4_and_url
    m = sdk(mavsdk.ComponentType.GROUND_STATION)
    assert m.add_any_connection(url) == mavsdk.ConnectionResult.SUCCESS
    system = m.first_autopilot(10.0)  # the example waits 3 s; a loaded machine, 10
    assert system is not None, "Timed out waiting for system"
    telemetry, action = Telemetry(system), Action(system)
    telemetry.set_rate_position(1.0)
    altitudes: list[float] = []
    telemetry.subscribe_position(lambda pos, _ud: altitudes.append(pos.relative_altitude_m))

    _until(telemetry.health_all_ok, WAIT_S, "vehicle ready to arm")
    action.arm()
    action.takeoff()
    sleep_for(10)  # "Let it hover for a bit before landing again."
    takeoff_alt = ap.params.get("MIS_TAKEOFF_ALT")
    assert -ap.truth().pos_ned_m[2] == pytest.approx(takeoff_alt, abs=0.15)
    # what the example prints (1 Hz, so the latest may be up to a second old)
    _until(lambda: altitudes and abs(altitudes[-1] - takeoff_alt) < 0.15, 5.0,
           "the printed altitude at the takeoff altitude")

    action.land()
    _until(lambda: not telemetry.in_air(), WAIT_S, "landed")
    # "We are relying on auto-disarming": COM_DISARM_LAND after touchdown
    _until(lambda: not telemetry.armed(), WAIT_S, "auto-disarm")
    assert ap.truth().landed and not ap.truth().armed


def test_mavsdk_offboard_velocity_ned_and_body_example(
        px4_and_url: tuple[MockAutopilot, str],
        sdk: Callable[[mavsdk.ComponentType], Any]) -> None:
    ap, url = px4_and_url
    m = sdk(mavsdk.ComponentType.GROUND_STATION)
    assert m.add_any_connection(url) == mavsdk.ConnectionResult.SUCCESS
    system = m.first_autopilot(10.0)
    assert system is not None, "Timed out waiting for system"
    action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
    _until(telemetry.health_all_ok, WAIT_S, "system ready")
    action.arm()
    action.takeoff()
    in_air = threading.Event()
    telemetry.subscribe_landed_state(
        lambda state, _ud: in_air.set() if state == LandedState.IN_AIR else None)
    assert in_air.wait(10 + 3), "Takeoff timed out."

    _offb_ctrl_ned(ap, offboard)
    _offb_ctrl_body(ap, offboard)

    action.land()
    _until(lambda: not telemetry.in_air(), WAIT_S, "landed")
    _until(lambda: not telemetry.armed(), WAIT_S, "auto-disarm")


def _heading_error_deg(ap: MockAutopilot, want_deg: float) -> float:
    return abs((math.degrees(ap.truth().yaw_rad) - want_deg + 180.0) % 360.0 - 180.0)


def _offb_ctrl_ned(ap: MockAutopilot, offboard: Offboard) -> None:
    """offboard.cpp ``offb_ctrl_ned``, with what each leg must have done."""
    stay = VelocityNedYaw(0.0, 0.0, 0.0, 0.0)
    offboard.set_velocity_ned(stay)  # "Send it once before starting offboard"
    offboard.start()                 # at once: no stream wait
    assert ap.truth().mode == "OFFBOARD"
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))  # turn to face East
    sleep_for(1)
    step_size, one_cycle = 0.01, 2.0 * math.pi
    north = []
    for i in range(2 * int(one_cycle / step_size)):  # "Go North and back South"
        offboard.set_velocity_ned(VelocityNedYaw(5.0 * math.sin(i * step_size), 0.0, 0.0,
                                                 90.0))
        north.append(ap.truth().pos_ned_m[0])
        time.sleep(0.01 * TIME_SCALE)
    assert _heading_error_deg(ap, 90.0) < 2.0  # faced East during the leg
    assert max(north) - north[0] > 1.0  # went north, then came back south (the loop's
    assert max(north) - north[-1] > 0.5  # lag leaves part of the way back at the end)
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 270.0))  # turn to face West
    sleep_for(2)
    _until(lambda: _heading_error_deg(ap, 270.0) < 2.0, 5.0, "facing West")
    z0 = ap.truth().pos_ned_m[2]
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 180.0))  # up 2 m/s, face South
    sleep_for(4)
    climbed = z0 - ap.truth().pos_ned_m[2]
    leg = 4 * TIME_SCALE
    assert 2.0 * leg - 1.0 < climbed < 2.0 * leg + 0.3  # 2 m/s, less the loop's lag
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))  # "down_and_north" as sent
    sleep_for(4)
    offboard.stop()
    assert ap.truth().mode != "OFFBOARD"


def _offb_ctrl_body(ap: MockAutopilot, offboard: Offboard) -> None:
    """offboard.cpp ``offb_ctrl_body``, with what each leg must have done."""
    stay = VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0)
    offboard.set_velocity_body(stay)
    offboard.start()
    yaw0, z0 = ap.truth().yaw_rad, ap.truth().pos_ned_m[2]
    offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0))  # turn cw, climb
    sleep_for(5)
    turned = math.degrees(ap.truth().yaw_rad - yaw0) % 360.0
    leg = 5 * TIME_SCALE
    assert turned == pytest.approx((60.0 * leg) % 360.0, abs=15.0)  # 60 deg/s clockwise
    assert z0 - ap.truth().pos_ned_m[2] > 1.0 * leg - 0.6  # climbed at 1 m/s
    offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, -60.0))  # back ccw
    sleep_for(5)
    offboard.set_velocity_body(stay)
    sleep_for(2)
    start, yaw_start = ap.truth().pos_ned_m.copy(), ap.truth().yaw_rad
    offboard.set_velocity_body(VelocityBodyYawspeed(5.0, 0.0, 0.0, 30.0))  # fly a circle
    path = 0.0
    last = start
    end = time.monotonic() + 15 * TIME_SCALE
    while time.monotonic() < end:
        time.sleep(0.05)
        p = ap.truth().pos_ned_m
        path += math.dist(p[:2], last[:2])
        last = p.copy()
    chord = math.dist(last[:2], start[:2])
    assert path > 5.0 * 15 * TIME_SCALE * 0.7  # flew at ~5 m/s (less the spin-up)
    arc = 30.0 * 15 * TIME_SCALE  # degrees turned at 30 deg/s
    assert math.degrees(ap.truth().yaw_rad - yaw_start) % 360.0 == pytest.approx(arc, abs=15.0)
    # a chord over an arc of angle A is sin(A/2) / (A/2) of its length (0.78 for 135 deg)
    half = math.radians(arc) / 2.0
    assert chord < (math.sin(half) / half + 0.1) * path
    offboard.set_velocity_body(stay)
    sleep_for(5)
    circle = VelocityBodyYawspeed(0.0, -5.0, 0.0, 30.0)  # "Fly a circle sideways"
    offboard.set_velocity_body(circle)
    sleep_for(15)
    offboard.set_velocity_body(stay)
    sleep_for(8)
    offboard.stop()


def test_pymavlink_gcs_loop_flies_the_arducopter() -> None:
    """The loop pymavlink users write: heartbeat out at 1 Hz, commands, read until."""
    port = free_udp_port()
    cfg = AutopilotConfig.model_validate({"dialect": "ardupilot",
                                          "links": [f"udpout://127.0.0.1:{port}"],
                                          "dynamics": {"model": "autopilot"}})
    with MockAutopilot(cfg) as ap:
        master = mavutil.mavlink_connection(f"udpin:0.0.0.0:{port}", source_system=255)
        try:
            _gcs_flight(ap, master)
        finally:
            master.close()


def _gcs_flight(ap: MockAutopilot, master: Any) -> None:
    assert master.wait_heartbeat(timeout=10) is not None
    master.set_mode("GUIDED")
    _recv_until(master, lambda: master.flightmode == "GUIDED", "GUIDED")
    master.arducopter_arm()
    master.motors_armed_wait()
    master.mav.command_long_send(master.target_system, master.target_component,
                                 mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0,
                                 3.0)
    ack = master.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    _recv_until(master, lambda: _rel_alt(master) > 2.9, "3 m")
    x0 = ap.truth().pos_ned_m[0]
    next_hb = 0.0
    end = time.monotonic() + 4.0
    while time.monotonic() < end:  # 1 m/s north at 10 Hz, GCS heartbeat at 1 Hz
        if time.monotonic() >= next_hb:
            master.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                      mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = time.monotonic() + 1.0
        master.mav.set_position_target_local_ned_send(
            0, master.target_system, master.target_component,
            mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 1.0, 0, 0, 0, 0, 0,
            0, 0)
        while master.recv_match(blocking=False) is not None:
            pass
        time.sleep(0.1)
    moved = ap.truth().pos_ned_m[0] - x0
    assert 4.0 - 1.5 < moved < 4.0  # 1 m/s for 4 s, less the shaping's spin-up
    master.set_mode("LAND")
    _recv_until(master, lambda: master.flightmode == "LAND", "LAND")
    master.motors_disarmed_wait()
    assert ap.truth().landed and not ap.truth().armed


def _rel_alt(master: Any) -> float:
    msg = master.messages.get("GLOBAL_POSITION_INT")
    return -math.inf if msg is None else msg.relative_alt / 1000.0


def _recv_until(master: Any, cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        master.recv_match(blocking=True, timeout=0.5)
