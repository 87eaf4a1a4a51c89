"""Both link backends against the real MockAutopilot over real UDP (PX4 SITL layout: the
autopilot sends to the link's udpin port).

Each case connects, reads telemetry, arms, enters OFFBOARD (PX4: while streaming; a
recent setpoint is what PX4 requires) or GUIDED (ArduPilot; Copter takes off first),
streams a velocity and checks the vehicle's *true* motion (MockAutopilot.truth()) against
the command.

Tolerances: true velocity within 0.15 m/s of the command (the mock's velocity loop has a
0.3 s time constant; streamed until it holds, up to 15 s), link telemetry position
within 0.3 m of the truth (30 Hz LOCAL_POSITION_NED, speed ~1 m/s).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import free_udp_port

from apf_mav.io.mavlink import CommandResult, LinkSettings, VehicleLink, connect_link
from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

BACKENDS = ["pymavlink", "mavsdk"]


@pytest.fixture
def rig(request: pytest.FixtureRequest) -> Iterator[tuple[VehicleLink, MockAutopilot]]:
    backend, dialect, vehicle = request.param
    port = free_udp_port()
    link = connect_link(LinkSettings(backend=backend, url=f"udpin://127.0.0.1:{port}"))
    ap = MockAutopilot(AutopilotConfig(dialect=dialect, vehicle=vehicle,
                                       links=[f"udpout://127.0.0.1:{port}"]))
    ap.start()
    try:
        yield link, ap
    finally:
        link.close()
        ap.stop()


def stream_for(link: VehicleLink, vel: np.ndarray, seconds: float,
               acc: np.ndarray | None = None) -> None:
    """Stream at ~20 Hz for a while, as the daemon's loop would."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.send_velocity(vel, acc)
        time.sleep(0.05)


def stream_until(link: VehicleLink, vel: np.ndarray, cond, timeout_s: float = 20.0,  # type: ignore[no-untyped-def]
                 acc: np.ndarray | None = None) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.send_velocity(vel, acc)
        if cond():
            return True
        time.sleep(0.05)
    return False


def engage(link: VehicleLink, vel: np.ndarray, acc: np.ndarray | None = None) -> CommandResult:
    """Request the offboard mode while streaming; PX4 answers TEMPORARILY_REJECTED until the
    stream is old enough, so retry (what the daemon does) for up to 15 s."""
    deadline = time.monotonic() + 15.0
    while True:
        fut = link.offboard_start_async()
        assert stream_until(link, vel, fut.done, acc=acc)
        res = fut.result()
        if res.accepted or time.monotonic() > deadline:
            return res
        stream_for(link, vel, 0.2, acc)


def check_motion(link: VehicleLink, ap: MockAutopilot, vel: np.ndarray, horizontal_only: bool,
                 acc: np.ndarray | None = None) -> None:
    def close_to_command() -> bool:
        v = ap.truth().vel_ned_m_s
        got = v[:2] if horizontal_only else v
        want = vel[:2] if horizontal_only else vel
        return bool(np.all(np.abs(got - want) <= 0.15))

    assert stream_until(link, vel, close_to_command, timeout_s=15.0, acc=acc), ap.truth()
    tel = link.telemetry()
    assert tel is not None
    assert np.linalg.norm(tel.pos_ned_m - ap.truth().pos_ned_m) < 0.3


def wait(cond, timeout_s: float = 15.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def mode_of(link: VehicleLink) -> str:
    t = link.telemetry()
    return t.mode if t is not None else ""


@pytest.mark.parametrize("rig", [(b, "px4", "multicopter") for b in BACKENDS], indirect=True,
                         ids=BACKENDS)
def test_px4_multicopter_offboard(rig: tuple[VehicleLink, MockAutopilot]) -> None:
    link, ap = rig
    assert link.wait_autopilot(15.0)
    # landed comes from EXTENDED_SYS_STATE (2 Hz), which may follow heartbeat and position
    assert wait(lambda: link.telemetry() is not None
                and link.telemetry().landed is not None)  # type: ignore[union-attr]
    t = link.telemetry()
    assert t is not None
    assert (t.dialect, t.vehicle, t.mode, t.armed, t.landed) == (
        "px4", "multicopter", "POSCTL", False, True)
    assert link.arm().accepted
    assert wait(lambda: (link.telemetry() or t).armed)
    vel = np.array([0.8, -0.4, -0.6])  # north, west, and climbing (PX4 climbs in offboard)
    res = engage(link, vel, acc=np.array([0.0, 0.0, 0.0]))
    assert res.accepted, res
    assert stream_until(link, vel, lambda: mode_of(link) == "OFFBOARD")
    check_motion(link, ap, vel, horizontal_only=False)
    assert stream_until(link, vel, lambda: ap.truth().pos_ned_m[2] < -0.5)  # it climbs
    assert link.offboard_stop().accepted
    assert wait(lambda: mode_of(link) == "LOITER")


@pytest.mark.parametrize("rig", [(b, "ardupilot", "rover") for b in BACKENDS], indirect=True,
                         ids=BACKENDS)
def test_ardupilot_rover_guided(rig: tuple[VehicleLink, MockAutopilot]) -> None:
    link, ap = rig
    assert link.wait_autopilot(15.0)
    t = link.telemetry()
    assert t is not None and (t.dialect, t.vehicle) == ("ardupilot", "rover")
    assert link.arm().accepted
    vel, acc = np.array([0.6, 0.8, 0.0]), np.array([0.3, 0.3, 0.0])
    res = engage(link, vel, acc)
    assert res.accepted, res
    assert wait(lambda: mode_of(link) == "GUIDED")
    check_motion(link, ap, vel, horizontal_only=True, acc=acc)

    def heading_error() -> float:
        v = ap.truth().vel_ned_m_s
        return abs(math.atan2(v[1], v[0]) - math.atan2(0.8, 0.6))

    assert stream_until(link, vel, lambda: heading_error() < 0.1, acc=acc), heading_error()
    assert ap._logic.setpoints_rejected == 0  # no acceleration ever reached the rover
    assert link.offboard_stop().accepted
    assert wait(lambda: mode_of(link) == "HOLD")


@pytest.mark.parametrize("rig", [(b, "ardupilot", "multicopter") for b in BACKENDS],
                         indirect=True, ids=BACKENDS)
def test_ardupilot_copter_guided_takeoff(rig: tuple[VehicleLink, MockAutopilot]) -> None:
    link, ap = rig
    assert link.wait_autopilot(15.0)
    assert link.set_mode("GUIDED").accepted
    assert wait(lambda: mode_of(link) == "GUIDED")
    assert link.arm().accepted
    assert link.takeoff(2.0).accepted
    assert wait(lambda: ap.truth().pos_ned_m[2] < -1.8, 20.0)
    vel = np.array([1.0, 0.0, 0.0])
    res = engage(link, vel, acc=np.array([0.2, 0.0, 0.0]))
    assert res.accepted, res
    check_motion(link, ap, vel, horizontal_only=True)
    assert link.set_mode("BRAKE").accepted
    assert wait(lambda: mode_of(link) == "BRAKE")


def test_mode_names_and_custom_modes_agree_with_the_mock() -> None:
    """The mode the link reports is the mock's own mode name, for every PX4 mode we set."""
    port = free_udp_port()
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}"))
    ap = MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{port}"])).start()
    try:
        assert link.wait_autopilot(15.0)
        for name in ("LOITER", "POSCTL", "ALTCTL"):
            assert link.set_mode(name).accepted
            assert wait(lambda n=name: mode_of(link) == n)  # type: ignore[misc]
            tel = link.telemetry()
            assert tel is not None and tel.custom_mode == modes.PX4_MODES[name]
            assert ap.truth().mode == name
    finally:
        link.close()
        ap.stop()


@pytest.mark.parametrize("backend", BACKENDS)
def test_tcp_transport(backend: str) -> None:
    """tcp:// (MAVSDK spelling tcpout://) to an autopilot serving TCP, like ArduPilot SITL."""
    from conftest import free_port

    port = free_port()
    ap = MockAutopilot(AutopilotConfig(dialect="ardupilot", vehicle="rover",
                                       links=[f"tcpin://127.0.0.1:{port}"])).start()
    try:
        link = connect_link(LinkSettings(backend=backend, url=f"tcp://127.0.0.1:{port}"))
        try:
            assert link.wait_autopilot(15.0)
            assert link.arm().accepted
            assert wait(lambda: ap.truth().armed)
        finally:
            link.close()
    finally:
        ap.stop()


def test_commands_survive_loss_and_delay() -> None:
    """10 % loss and 50 ms delay each way: retries get every command through."""
    port = free_udp_port()
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}"))
    ap = MockAutopilot(AutopilotConfig.model_validate({
        "links": [f"udpout://127.0.0.1:{port}"],
        "faults": {"seed": 3, "both": {"loss_probability": 0.1, "delay_ms": 50.0}}})).start()
    try:
        assert link.wait_autopilot(15.0)
        results = [link.set_mode(name) for name in ("LOITER", "ALTCTL", "POSCTL") * 4]
        assert all(r.accepted for r in results), [r for r in results if not r.accepted]
        assert all(r.elapsed_s >= 0.1 for r in results)  # the 2 x 50 ms round trip
        assert wait(lambda: mode_of(link) == "POSCTL")
        assert link.arm().accepted
    finally:
        link.close()
        ap.stop()


@pytest.mark.parametrize("backend", BACKENDS)
def test_px4_takeoff_altitude_is_sent_amsl(backend: str) -> None:
    """PX4 reads NAV_TAKEOFF param7 as AMSL: the link adds the home altitude, so the
    vehicle climbs to the 3 m asked, not to MIS_TAKEOFF_ALT (set to 8 m here)."""
    port = free_udp_port()
    link = connect_link(LinkSettings(backend=backend, url=f"udpin://127.0.0.1:{port}"))
    ap = MockAutopilot(AutopilotConfig.model_validate({
        "links": [f"udpout://127.0.0.1:{port}"], "params": {"MIS_TAKEOFF_ALT": 8.0}})).start()
    try:
        assert isinstance(link, VehicleLink)
        assert link.wait_autopilot(15.0)
        assert wait(lambda: (link.telemetry() is not None
                             and link.telemetry().home_alt_amsl_m is not None))  # type: ignore[union-attr]
        tel = link.telemetry()
        assert tel is not None and tel.home_alt_amsl_m == pytest.approx(488.0, abs=0.01)
        assert link.arm().accepted
        assert link.takeoff(3.0).accepted
        assert wait(lambda: mode_of(link) == "TAKEOFF")
        assert wait(lambda: ap.truth().pos_ned_m[2] < -2.8, 20.0)
        assert wait(lambda: abs(ap.truth().vel_ned_m_s[2]) < 0.05, 20.0)
        assert ap.truth().pos_ned_m[2] == pytest.approx(-3.0, abs=0.2)
    finally:
        link.close()
        ap.stop()


def test_tcp_link_reconnects_when_the_autopilot_restarts() -> None:
    """ArduPilot SITL restarts: the tcp link notices EOF, reconnects, hears it again."""
    from conftest import free_port

    port = free_port()
    cfg = AutopilotConfig(dialect="ardupilot", vehicle="rover",
                          links=[f"tcpin://127.0.0.1:{port}"])
    ap = MockAutopilot(cfg).start()
    link = connect_link(LinkSettings(url=f"tcp://127.0.0.1:{port}"))
    try:
        assert link.wait_autopilot(15.0)
        ap.stop()
        assert wait(lambda: not link.autopilot_alive(), 15.0)
        ap = MockAutopilot(cfg).start()
        assert wait(link.autopilot_alive, 15.0)
        assert link.arm().accepted
        assert ap.truth().armed
    finally:
        link.close()
        ap.stop()


def test_udpout_to_an_autopilot_that_listens() -> None:
    """udpout://: the peer is configured; the link introduces itself with a heartbeat
    (the mock's udpin link answers whoever talks), then hears and commands it."""
    ap = MockAutopilot(AutopilotConfig(links=["udpin://127.0.0.1:0"])).start()
    try:
        port = ap.port("udpin://127.0.0.1:0")
        link = connect_link(LinkSettings(url=f"udpout://127.0.0.1:{port}"))
        try:
            assert wait(lambda: (link.send_heartbeat(True), link.autopilot_alive())[1])
            assert link.wait_autopilot(15.0)
            assert link.arm().accepted
            assert wait(lambda: ap.truth().armed)
            assert link.stats.foreign_address == 0 and link.stats.unsent_no_peer == 0
        finally:
            link.close()
    finally:
        ap.stop()
