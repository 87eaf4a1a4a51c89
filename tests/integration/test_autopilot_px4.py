"""The mock autopilot as PX4 multicopter, over real UDP with a pymavlink client.

The velocity loop here is the first-order model (``dynamics.model = "first_order"``, time
constant 0.3 s): these tests are about the MAVLink contract; PX4's own velocity PID is
checked against its transfer function in tests/unit/test_vehicle_loops.py.
Tolerances (stated, measured): a streamed velocity setpoint is followed in steady state
(after 5 time constants) to within 0.05 m/s, and LOCAL_POSITION_NED displacement over a
measured interval matches v * dt to within 3 % + 0.02 m. Failsafe delays are measured
from the client's last setpoint and must fall within [COM_OF_LOSS_T - 0.05 s,
COM_OF_LOSS_T + 0.6 s] (heartbeat at 20 Hz for resolution; margin for a loaded machine).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
from autopilot_client import ApClient
from conftest import free_udp_port
from pymavlink import mavutil

from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = pytest.mark.integration

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4


def _config(port: int, **over: object) -> AutopilotConfig:
    base: dict[str, object] = {"links": [f"udpout://127.0.0.1:{port}"],
                               "dynamics": {"model": "first_order"},
                               "stream_rates_hz": {"HEARTBEAT": 10.0},  # quicker checks
                               "params": {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 5,
                                          "MIS_TAKEOFF_ALT": 1.5, "MPC_TKO_SPEED": 3.0,
                                          "MPC_LAND_SPEED": 2.0, "COM_DISARM_LAND": 0.5}}
    base.update(over)
    return AutopilotConfig.model_validate(base)


@pytest.fixture
def px4() -> Iterator[tuple[MockAutopilot, ApClient]]:
    port = free_udp_port()
    ap = MockAutopilot(_config(port))
    ap.start()
    client = None
    try:
        client = ApClient(port)
        yield ap, client
        assert ap.running and ap.error is None  # no thread died during the test
    finally:
        if client is not None:
            client.close()
        ap.stop()


def test_heartbeat_encoding_and_mavutil_mode_names(px4: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = px4
    hb = c.heartbeat
    assert hb.autopilot == modes.MAV_AUTOPILOT_PX4
    assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    assert hb.base_mode & modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == modes.PX4_MODES["POSCTL"] == 196608
    assert mavutil.mode_string_v10(hb) == "POSCTL"
    assert c.conn.flightmode == "POSCTL"
    assert c.arm() == ACCEPTED
    hb = c.wait("HEARTBEAT", lambda m: m.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mavutil.mavlink.MAV_STATE_ACTIVE
    assert c.conn.motors_armed()
    assert ap.truth().armed
    for name in ("LOITER", "RTL", "LAND", "POSCTL"):
        main, sub = modes.px4_decode(modes.PX4_MODES[name])
        assert c.set_mode_px4(main, sub) == ACCEPTED
        assert mavutil.mode_string_v10(c.wait_mode(name)) == name
        assert c.conn.flightmode == name


def test_offboard_needs_a_recent_setpoint_not_a_stream(
        px4: tuple[MockAutopilot, ApClient]) -> None:
    """PX4's offboardCheck.cpp: the newest setpoint younger than COM_OF_LOSS_T (0.5 s
    here) is enough; no minimum streaming time."""
    ap, c = px4
    assert c.arm() == ACCEPTED
    assert c.set_mode_px4(modes.Px4Main.OFFBOARD) == TEMPORARILY_REJECTED  # none yet
    assert c.mode_after_next_heartbeat() == "POSCTL"
    assert any("Offboard is currently not available" in t for t in c.statustexts)
    c.setpoint((0.0, 0.0, 0.0))  # one setpoint, then the switch: MAVSDK's canonical start
    assert c.set_mode_px4(modes.Px4Main.OFFBOARD) == ACCEPTED
    c.wait_mode("OFFBOARD")
    # no more setpoints: offboard is lost after COM_OF_LOSS_T, and a switch back needs a
    # fresh one
    c.wait_mode("LOITER", timeout=5.0)
    assert c.set_mode_px4(modes.Px4Main.OFFBOARD) == TEMPORARILY_REJECTED
    assert ap.truth().mode == "LOITER"


def test_streamed_velocity_moves_local_position(px4: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = px4
    vel = (1.0, -0.5, -0.8)  # north, east, up 0.8 m/s: PX4 climbs from an offboard setpoint
    assert c.arm() == ACCEPTED
    with c.stream(vel):
        _wait_first_setpoint(ap)
        assert c.set_mode_px4(modes.Px4Main.OFFBOARD) == ACCEPTED
        c.wait_mode("OFFBOARD")
        time.sleep(5 * ap.config.dynamics.velocity_time_constant_s + 0.5)
        first = c.position()
        time.sleep(1.0)
        second = c.position()
    dt = (second.time_boot_ms - first.time_boot_ms) / 1000.0
    assert dt > 0.5
    for got, want in zip((second.vx, second.vy, second.vz), vel, strict=True):
        assert got == pytest.approx(want, abs=0.05)
    for a, b, want in zip((first.x, first.y, first.z), (second.x, second.y, second.z), vel,
                          strict=True):
        assert b - a == pytest.approx(want * dt, rel=0.03, abs=0.02)
    assert not ap.truth().landed
    stats = ap.stats()
    assert stats["setpoints_accepted"] >= 40 and stats["setpoints_rejected"] == 0
    assert stats["setpoints_with_nan"] == 0


@pytest.mark.parametrize(("action", "fallback"), [(5, "LOITER"), (0, "POSCTL"), (4, "LAND")])
def test_offboard_loss_failsafe_after_com_of_loss_t(px4: tuple[MockAutopilot, ApClient],
                                                    action: int, fallback: str) -> None:
    ap, c = px4
    loss_t = 0.5
    assert c.set_param("COM_OBL_RC_ACT", _int_bytes(action), 6).param_value == \
        _int_bytes(action)
    assert c.set_rate(mavutil.mavlink.MAVLINK_MSG_ID_HEARTBEAT, 20.0) == ACCEPTED
    assert c.arm() == ACCEPTED
    with c.stream((0.0, 0.0, -1.0)) as sent:
        _wait_first_setpoint(ap)
        assert c.set_mode_px4(modes.Px4Main.OFFBOARD) == ACCEPTED
        c.wait_mode("OFFBOARD")
        time.sleep(1.0)
    last_sent = sent["last_sent"]
    c.wait_mode(fallback, timeout=5.0)
    delay = time.monotonic() - last_sent
    events = ap.failsafe_events()
    assert [e[1:] for e in events] == [("offboard_loss", fallback)]
    assert loss_t - 0.05 <= delay <= loss_t + 0.6, f"failsafe after {delay:.3f} s"
    assert any("offboard" in t.lower() for t in c.statustexts)


def _wait_first_setpoint(ap: MockAutopilot, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while ap.stats()["setpoints_accepted"] == 0:
        assert time.monotonic() < deadline, "the mock took no setpoint"
        time.sleep(0.01)  # polling period


def _int_bytes(value: int) -> float:
    """PX4 sends int32 parameters byte-wise in the float field."""
    import struct

    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def test_disarm_rules_and_preflight_auto_disarm(px4: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = px4
    assert c.set_param("COM_DISARM_PRFLT", 0.5).param_value == pytest.approx(0.5)
    assert c.arm() == ACCEPTED
    armed_at = time.monotonic()
    c.wait("HEARTBEAT", lambda m: not m.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED,
           timeout=5.0)
    waited = time.monotonic() - armed_at
    assert 0.45 <= waited <= 1.2, f"auto-disarmed after {waited:.2f} s"  # 10 Hz heartbeat
    assert not ap.truth().armed
    assert c.set_param("COM_DISARM_PRFLT", 10.0).param_value == pytest.approx(10.0)
    assert c.arm() == ACCEPTED
    assert c.command(22, *[math.nan] * 7) == ACCEPTED  # takeoff to MIS_TAKEOFF_ALT
    c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 3)  # TAKEOFF
    c.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.0, timeout=10.0)
    assert ap.truth().mode == "TAKEOFF"
    assert c.command(400, 0.0) == DENIED  # in the air
    assert ap.truth().armed
    assert c.command(400, 0.0, 21196.0) == ACCEPTED  # forced
    c.wait("LOCAL_POSITION_NED", lambda m: m.z >= 0.0, timeout=10.0)  # falls
    assert ap.truth().landed and not ap.truth().armed


def test_takeoff_then_loiter_at_mis_takeoff_alt(px4: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = px4
    assert c.command(22, *[math.nan] * 7) == DENIED  # disarmed
    assert c.arm() == ACCEPTED
    assert c.command(22, *[math.nan] * 7) == ACCEPTED
    c.wait_mode("TAKEOFF")
    c.wait_mode("LOITER", timeout=10.0)
    pos = c.position()
    assert -pos.z == pytest.approx(1.5, abs=0.1)  # MIS_TAKEOFF_ALT
    c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 2)  # IN_AIR
    assert c.command(21) == ACCEPTED  # land
    c.wait_mode("LAND")
    c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, timeout=15.0)
    c.wait("HEARTBEAT", lambda m: not m.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED,
           timeout=10.0)  # COM_DISARM_LAND
    assert ap.truth().landed


def test_health_landed_state_and_wgs84_global_position() -> None:
    port = free_udp_port()
    north, east = 100.0, -50.0
    with MockAutopilot(_config(port), initial_position_ned=(north, east, 0.0)) as ap:
        c = ApClient(port)
        try:
            st = c.wait("SYS_STATUS")
            m = mavutil.mavlink
            for bit in (m.MAV_SYS_STATUS_SENSOR_GPS, m.MAV_SYS_STATUS_PREARM_CHECK):
                assert st.onboard_control_sensors_present & bit
                assert st.onboard_control_sensors_enabled & bit
                assert st.onboard_control_sensors_health & bit
            assert c.wait("EXTENDED_SYS_STATE").landed_state == m.MAV_LANDED_STATE_ON_GROUND
            g = c.wait("GLOBAL_POSITION_INT")
            home = ap.config.home
            # WGS84 radii of curvature at home: meridian M, prime vertical N; 100 m away the
            # first-order offsets dlat = n / M, dlon = e / (N cos lat0) are exact to < 1 mm
            a, e2 = 6_378_137.0, 6.69437999014e-3
            s2 = math.sin(math.radians(home.lat_deg)) ** 2
            m_r = a * (1.0 - e2) / (1.0 - e2 * s2) ** 1.5
            n_r = a / math.sqrt(1.0 - e2 * s2)
            lat = home.lat_deg + math.degrees(north / m_r)
            lon = home.lon_deg + math.degrees(east / (n_r * math.cos(math.radians(home.lat_deg))))
            assert abs(g.lat - lat * 1e7) <= 1.0 and abs(g.lon - lon * 1e7) <= 1.0
            # 112 m from home on the ellipsoid's tangent plane: the surface is 1 mm lower
            assert abs(g.alt - home.alt_m * 1000) <= 2 and g.relative_alt == 0
            hp = c.wait("HOME_POSITION")
            assert (hp.latitude, hp.longitude) == (round(home.lat_deg * 1e7),
                                                   round(home.lon_deg * 1e7))
            assert (hp.x, hp.y, hp.z) == (0.0, 0.0, 0.0)  # home is the origin at boot
            c.wait("ATTITUDE")
            c.wait("SYSTEM_TIME")
        finally:
            c.close()


def test_position_and_body_frame_setpoints_and_command_int(
        px4: tuple[MockAutopilot, ApClient]) -> None:
    ap, c = px4
    assert c.arm() == ACCEPTED
    target = (2.0, 1.0, -3.0)
    mask = modes.MASK_POSITION & ~modes.TypeMask.IGNORE_YAW  # position + yaw
    with c.stream((0.0, 0.0, 0.0), mask=mask, pos=target, yaw=math.pi / 2):
        _wait_first_setpoint(ap)
        # DO_SET_MODE as COMMAND_INT this time
        c.send("command_int_send", 1, 1, 1, 176, 0, 0,
               float(modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 6.0, 0.0, 0.0, 0, 0, 0.0)
        assert c.wait("COMMAND_ACK", lambda m: m.command == 176).result == ACCEPTED
        c.wait("LOCAL_POSITION_NED",
               lambda m: math.dist((m.x, m.y, m.z), target) < 0.1, timeout=15.0)
    assert ap.truth().yaw_rad == pytest.approx(math.pi / 2)  # facing east
    # BODY_NED forward = east now
    with c.stream((1.0, 0.0, 0.0), frame=modes.MAV_FRAME_BODY_NED):
        time.sleep(2.0)
        pos = c.position()
    assert (pos.vx, pos.vy) == pytest.approx((0.0, 1.0), abs=0.05)
    # an unsupported frame is dropped: the offboard stream is lost, the failsafe holds
    with c.stream((1.0, 0.0, 0.0), frame=mavutil.mavlink.MAV_FRAME_GLOBAL_INT):
        c.wait_mode("LOITER", timeout=5.0)
