"""MAVSDK backend specifics, over real UDP: the setpoint watchdog, stop_setpoints, ACK
timeouts, connection errors.

MAVSDK re-sends the last setpoint at 20 Hz by itself; the first test shows the hazard
(with the watchdog set long, the peer keeps receiving the last velocity after the
planner stopped), the next ones that the watchdog brakes (zero velocity within
setpoint_watchdog_s + margin) and then hands over to the hold mode. Timing figures are
measured at the receiving peer from the time of the last send_velocity call; margins
are generous for a loaded 2-core machine. A "quiet" window (nothing sent) ends on an
event, not a clock: the peer has received two more of MAVSDK's 1 Hz heartbeats.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import free_udp_port
from link_peer import PeerAutopilot, PeerConfig

from apf_mav.io.mavlink import LinkError, LinkSettings, VehicleLink, connect_link
from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

WATCHDOG_S = 0.5
VEL = np.array([1.0, 0.0, 0.0])


def mavsdk_link(port: int, **extra: object) -> VehicleLink:
    return connect_link(LinkSettings(backend="mavsdk", url=f"udpin://127.0.0.1:{port}",
                                     **extra))  # type: ignore[arg-type]


def wait(cond, timeout_s: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def stream_for(link: VehicleLink, vel: np.ndarray, seconds: float) -> float:
    """Stream at ~20 Hz; returns the time of the last send_velocity call."""
    end = time.monotonic() + seconds
    last = time.monotonic()
    while time.monotonic() < end:
        link.send_velocity(vel)
        last = time.monotonic()
        time.sleep(0.05)
    return last


@pytest.fixture
def engaged(request: pytest.FixtureRequest) -> Iterator[tuple[VehicleLink, PeerAutopilot]]:
    """A MAVSDK link flying offboard (PX4 peer), streaming VEL."""
    port = free_udp_port()
    link = mavsdk_link(port, setpoint_watchdog_s=request.param)
    peer = PeerAutopilot(PeerConfig(port)).start()
    try:
        assert link.wait_autopilot(15.0)
        assert link.arm().accepted
        link.send_velocity(VEL)
        assert link.offboard_start().accepted
        assert peer.custom_mode == modes.PX4_MODES["OFFBOARD"]
        yield link, peer
    finally:
        link.close()
        peer.stop()


def setpoints_after(peer: PeerAutopilot, t: float) -> list[tuple[float, float]]:
    return [(r.t - t, r.msg.vx) for r in peer.messages("SET_POSITION_TARGET_LOCAL_NED")
            if r.t > t]


def heartbeats_after(peer: PeerAutopilot, t: float) -> int:
    return sum(1 for r in peer.messages("HEARTBEAT") if r.t > t)


def last_setpoint_t(peer: PeerAutopilot) -> float:
    sps = peer.messages("SET_POSITION_TARGET_LOCAL_NED")
    return sps[-1].t if sps else 0.0


@pytest.mark.parametrize("engaged", [10.0], indirect=True)
def test_without_watchdog_mavsdk_keeps_flying_the_last_setpoint(
        engaged: tuple[VehicleLink, PeerAutopilot]) -> None:
    link, peer = engaged
    t_last = stream_for(link, VEL, 0.5)
    # MAVSDK re-sends at ~20 Hz: 15 setpoints more than 1 s after the planner went quiet
    assert wait(lambda: sum(dt > 1.0 for dt, _ in setpoints_after(peer, t_last)) >= 15)
    late = [vx for dt, vx in setpoints_after(peer, t_last) if dt > 1.0]
    assert set(late) == {1.0}  # ...of the last velocity: the hazard the watchdog closes
    assert link.stats.watchdog_trips == 0


@pytest.mark.parametrize("engaged", [WATCHDOG_S], indirect=True)
def test_watchdog_brakes_then_holds(engaged: tuple[VehicleLink, PeerAutopilot]) -> None:
    link, peer = engaged
    t_last = stream_for(link, VEL, 0.5)
    assert wait(lambda: peer.custom_mode == modes.PX4_MODES["LOITER"], 15.0)
    sps = setpoints_after(peer, t_last)
    first_zero = next(dt for dt, vx in sps if vx == 0.0)
    # zero velocity (a brake) after the watchdog time, not before, within a margin
    assert WATCHDOG_S - 0.05 <= first_zero <= WATCHDOG_S + 0.5, first_zero
    assert all(vx == 1.0 for dt, vx in sps if dt < first_zero)
    assert all(vx == 0.0 for dt, vx in sps if dt >= first_zero)
    hold_cmd = [c for c in peer.commands if c[0] == 176]
    assert hold_cmd, "the hold mode was requested"
    assert link.stats.watchdog_trips == 1
    # after the hand-over nothing more is re-sent
    t_hold = time.monotonic()
    assert wait(lambda: heartbeats_after(peer, t_hold) >= 2)
    assert [dt for dt, _ in setpoints_after(peer, t_hold) if dt > 0.5] == []


@pytest.mark.parametrize("engaged", [WATCHDOG_S], indirect=True)
def test_streaming_again_after_a_brake_resumes(engaged: tuple[VehicleLink, PeerAutopilot],
                                                ) -> None:
    link, peer = engaged
    t_last = stream_for(link, VEL, 0.3)
    assert wait(lambda: any(vx == 0.0 for _, vx in setpoints_after(peer, t_last)))
    t_resume = stream_for(link, VEL * 0.5, 0.5)
    assert setpoints_after(peer, t_resume - 0.2)[-1][1] == 0.5
    assert peer.custom_mode == modes.PX4_MODES["OFFBOARD"]
    assert link.stats.watchdog_trips == 1


@pytest.mark.parametrize("engaged", [10.0], indirect=True)
def test_stop_setpoints_stops_mavsdk_without_a_mode_change(
        engaged: tuple[VehicleLink, PeerAutopilot]) -> None:
    link, peer = engaged
    stream_for(link, VEL, 0.3)
    n_cmds = len(peer.commands)
    link.stop_setpoints()
    t_stop = time.monotonic()
    assert wait(lambda: heartbeats_after(peer, t_stop) >= 2)
    assert [dt for dt, _ in setpoints_after(peer, t_stop) if dt > 0.2] == []
    assert peer.custom_mode == modes.PX4_MODES["OFFBOARD"]  # the mode was not touched
    assert [c for c in peer.commands[n_cmds:] if c[0] == 176] == []


def test_no_ack_gives_a_timeout_result() -> None:
    port = free_udp_port()
    link = mavsdk_link(port)
    peer = PeerAutopilot(PeerConfig(port, ack_policy="never")).start()
    try:
        assert link.wait_autopilot(15.0)
        t0 = time.monotonic()
        res = link.arm()
        assert res.timed_out and not res.accepted and res.detail == "TIMEOUT"
        res2 = link.set_mode("LOITER")
        assert res2.timed_out
        assert time.monotonic() - t0 < 20.0
        assert sum(1 for c in peer.commands if c[0] == 400) >= 2  # MAVSDK retried
    finally:
        link.close()
        peer.stop()


def test_bad_serial_device_is_a_clear_error() -> None:
    with pytest.raises(LinkError, match="MAVSDK cannot open serial:///dev/nonexistent"):
        connect_link(LinkSettings(backend="mavsdk", url="serial:///dev/nonexistent:57600"))


def test_watchdog_stops_the_mock_vehicle() -> None:
    """Against the mock autopilot: the vehicle stops and ends in LOITER (hold)."""
    port = free_udp_port()
    link = mavsdk_link(port, setpoint_watchdog_s=WATCHDOG_S)
    ap = MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{port}"])).start()
    try:
        assert link.wait_autopilot(15.0)
        assert link.arm().accepted
        vel = np.array([1.0, 0.0, -0.5])
        deadline = time.monotonic() + 15
        res = None
        while time.monotonic() < deadline:
            fut = link.offboard_start_async()
            while not fut.done():
                stream_for(link, vel, 0.05)
            res = fut.result()
            if res.accepted:
                break
            stream_for(link, vel, 0.2)
        assert res is not None and res.accepted, res
        deadline = time.monotonic() + 10.0
        while np.linalg.norm(ap.truth().vel_ned_m_s - vel) >= 0.2:
            assert time.monotonic() < deadline, ap.truth()
            stream_for(link, vel, 0.05)
        assert wait(lambda: ap.truth().mode == "LOITER", 10.0)
        assert wait(lambda: np.linalg.norm(ap.truth().vel_ned_m_s) < 0.1, 10.0)
        assert link.stats.watchdog_trips == 1
        # our watchdog acted, not the autopilot's own offboard-loss failsafe
        assert [e for e in ap.failsafe_events() if e[1] == "offboard_loss"] == []
    finally:
        link.close()
        ap.stop()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_px4_takeoff_params_arrive_as_nan_not_zero(backend: str) -> None:
    """PX4 reads NaN lat/lon as "here": a 0 would mean 0 deg N 0 deg E. MAVSDK's JSON path
    must carry NaN (as null), not 0. Without HOME_POSITION param7 is NaN too."""
    import math

    port = free_udp_port()
    link = connect_link(LinkSettings(backend=backend, url=f"udpin://127.0.0.1:{port}"))
    peer = PeerAutopilot(PeerConfig(port)).start()
    try:
        assert link.wait_autopilot(15.0)
        assert link.takeoff(3.0).accepted
        cmd = [r.msg for r in peer.messages("COMMAND_LONG") if r.msg.command == 22][-1]
        assert all(math.isnan(x) for x in (cmd.param4, cmd.param5, cmd.param6, cmd.param7))
    finally:
        link.close()
        peer.stop()


@pytest.mark.parametrize("engaged", [WATCHDOG_S], indirect=True)
def test_watchdog_never_takes_the_mode_from_a_pilot(
        engaged: tuple[VehicleLink, PeerAutopilot]) -> None:
    """The pilot switched to POSCTL and the planner went quiet: the watchdog stops the
    setpoints but sends no mode change (MAVSDK's Offboard.stop() would send Hold)."""
    link, peer = engaged
    t_last = stream_for(link, VEL, 0.3)
    with peer.lock:
        peer.custom_mode = modes.PX4_MODES["POSCTL"]  # the pilot's switch
    n_cmds = len(peer.commands)
    # the watchdog braked, then stopped the stream: two heartbeats since the last setpoint
    assert wait(lambda: link.stats.watchdog_trips == 1
                and heartbeats_after(peer, last_setpoint_t(peer)) >= 2)
    assert any(vx == 0.0 for _, vx in setpoints_after(peer, t_last))  # the brake
    assert peer.custom_mode == modes.PX4_MODES["POSCTL"]
    assert [c for c in peer.commands[n_cmds:] if c[0] == 176] == []
    t_check = time.monotonic()
    assert wait(lambda: heartbeats_after(peer, t_check) >= 2)
    assert [dt for dt, _ in setpoints_after(peer, t_check) if dt > 0.2] == []
    assert link.stats.watchdog_trips == 1
