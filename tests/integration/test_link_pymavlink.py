"""The pymavlink link over real UDP against a real pymavlink peer autopilot.

Covers: telemetry from the pinned autopilot, arming, OFFBOARD (PX4) / GUIDED (ArduPilot)
while streaming, the vehicle moving as commanded, type masks per dialect, refused
non-finite setpoints, pinning against a second system, and ACK timeout/retry/IN_PROGRESS.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import free_udp_port
from link_peer import PeerAutopilot, PeerConfig, wait_until

from apf_mav.io.mavlink import LinkSettings, VehicleLink, connect_link
from apf_mav.io.mavlink import protocol as modes

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


@pytest.fixture
def port() -> int:
    return free_udp_port()


def open_pair(port: int, **peer: object) -> tuple[VehicleLink, PeerAutopilot]:
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}"))
    p = PeerAutopilot(PeerConfig(port, **peer)).start()  # type: ignore[arg-type]
    return link, p


@pytest.fixture
def px4(port: int) -> Iterator[tuple[VehicleLink, PeerAutopilot]]:
    link, peer = open_pair(port)
    try:
        yield link, peer
    finally:
        link.close()
        peer.stop()


def stream_until(link: VehicleLink, vel: np.ndarray, cond, timeout_s: float = 20.0,  # type: ignore[no-untyped-def]
                 acc: np.ndarray | None = None) -> bool:
    """Stream at ~20 Hz until cond() holds, as the daemon's loop would."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.send_velocity(vel, acc)
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_telemetry_arm_offboard_and_motion_px4(px4: tuple[VehicleLink, PeerAutopilot]) -> None:
    link, peer = px4
    assert link.wait_autopilot(10.0)
    # landed comes from EXTENDED_SYS_STATE, which may follow the first heartbeat/position
    assert stream_until(link, np.zeros(3), lambda: (link.telemetry() is not None
                                                    and link.telemetry().landed is not None))  # type: ignore[union-attr]
    t = link.telemetry()
    assert t is not None
    assert (t.dialect, t.vehicle, t.sysid, t.compid) == ("px4", "multicopter", 1, 1)
    assert (t.mode, t.armed, t.landed) == ("LOITER", False, True)
    assert t.heartbeat_age_s < link.settings.heartbeat_timeout_s
    assert link.autopilot_alive()

    assert link.arm().accepted
    vel = np.array([1.0, -0.5, 0.0])
    # OFFBOARD requested while the loop keeps streaming (PX4 needs the stream first).
    fut = link.offboard_start_async()
    assert stream_until(link, vel, fut.done)
    res = fut.result()
    assert res.accepted and res.attempts == 1
    assert stream_until(link, vel, lambda: (link.telemetry() or t).mode == "OFFBOARD")
    start = link.telemetry()
    assert start is not None and start.armed
    assert stream_until(link, vel, lambda: (link.telemetry() or t).pos_ned_m[0]
                        > start.pos_ned_m[0] + 1.0)
    end = link.telemetry()
    assert end is not None
    moved = end.pos_ned_m - start.pos_ned_m
    # direction as commanded: east/north = -0.5, down unchanged
    assert moved[1] / moved[0] == pytest.approx(-0.5, abs=0.05)
    assert moved[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(end.vel_ned_m_s, vel)
    sp = peer.messages("SET_POSITION_TARGET_LOCAL_NED")[-1].msg
    assert (sp.type_mask, sp.coordinate_frame) == (modes.MASK_VELOCITY, modes.MAV_FRAME_LOCAL_NED)
    assert (sp.target_system, sp.target_component) == (1, 1)
    assert link.stats.setpoints_sent >= len(peer.messages("SET_POSITION_TARGET_LOCAL_NED"))


def test_acceleration_feed_forward_px4(px4: tuple[VehicleLink, PeerAutopilot]) -> None:
    link, peer = px4
    assert link.wait_autopilot(10.0)
    link.send_velocity(np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3]))
    assert peer.wait_for(lambda: peer.messages("SET_POSITION_TARGET_LOCAL_NED"))
    sp = peer.messages("SET_POSITION_TARGET_LOCAL_NED")[-1].msg
    assert sp.type_mask == modes.MASK_VELOCITY_ACCEL == 3079
    assert (sp.vx, sp.vy, sp.vz) == (1.0, 2.0, 3.0)
    assert (sp.afx, sp.afy, sp.afz) == pytest.approx((0.1, 0.2, 0.3))


def test_ardupilot_rover_guided_never_gets_acceleration(port: int) -> None:
    link, peer = open_pair(port, dialect="ardupilot", vehicle="rover")
    try:
        assert link.wait_autopilot(10.0)
        t = link.telemetry()
        assert t is not None and (t.dialect, t.vehicle, t.mode) == ("ardupilot", "rover",
                                                                     "LOITER")
        assert link.arm().accepted
        res = link.offboard_start()  # GUIDED: no stream needed first on ArduPilot
        assert res.accepted
        assert peer.commands[-1][0] == 176 and peer.custom_mode == 15  # Rover GUIDED
        vel, acc = np.array([0.0, 1.0, 0.0]), np.array([0.5, 0.5, 0.0])
        assert stream_until(link, vel, lambda: (link.telemetry() or t).pos_ned_m[1] > 0.5,
                            acc=acc)
        masks = {r.msg.type_mask for r in peer.messages("SET_POSITION_TARGET_LOCAL_NED")}
        assert masks == {modes.MASK_VELOCITY}
        assert all(r.msg.afx == r.msg.afy == 0.0
                   for r in peer.messages("SET_POSITION_TARGET_LOCAL_NED"))
        assert link.offboard_stop().accepted
        assert peer.custom_mode == modes.ARDUROVER_MODES["HOLD"]
    finally:
        link.close()
        peer.stop()


def test_ardupilot_copter_modes(port: int) -> None:
    link, peer = open_pair(port, dialect="ardupilot", vehicle="multicopter")
    try:
        assert link.wait_autopilot(10.0)
        assert link.set_mode("GUIDED").accepted and peer.custom_mode == 4
        assert link.offboard_stop().accepted and peer.custom_mode == 17  # BRAKE
        assert link.land().accepted and peer.custom_mode == 9
        with pytest.raises(ValueError, match="not a ardupilot multicopter mode"):
            link.set_mode("OFFBOARD")
    finally:
        link.close()
        peer.stop()


@pytest.mark.parametrize("bad", [
    np.array([np.nan, 0.0, 0.0]), np.array([0.0, np.inf, 0.0]), np.array([1.0, 2.0]),
])
def test_non_finite_or_misshapen_setpoints_are_refused(
        px4: tuple[VehicleLink, PeerAutopilot], bad: np.ndarray) -> None:
    link, peer = px4
    assert link.wait_autopilot(10.0)
    with pytest.raises(ValueError, match="vel_ned_m_s"):
        link.send_velocity(bad)
    with pytest.raises(ValueError, match="acc_ned_m_s2"):
        link.send_velocity(np.zeros(3), np.array([0.0, np.nan, 0.0]))
    assert link.stats.setpoints_sent == 0
    # a heartbeat marks the end of what we sent: the peer saw no setpoint before it
    link.send_heartbeat(True)
    assert peer.wait_for(lambda: peer.messages("HEARTBEAT"))
    assert peer.messages("SET_POSITION_TARGET_LOCAL_NED") == []
    hb = peer.messages("HEARTBEAT")[0].msg
    assert (hb.type, hb.get_srcSystem(), hb.get_srcComponent()) == (18, 1, 191)


def test_pinned_autopilot_ignores_another_system(port: int) -> None:
    """A second system (sysid 2, in OFFBOARD, acking everything) speaking through the
    autopilot's own address, as a router would forward it, changes nothing."""
    link, peer = open_pair(port, ack_policy="never", extra_sysid=2)
    try:
        assert link.wait_autopilot(10.0)
        assert wait_until(lambda: link.stats.foreign >= 20)
        t = link.telemetry()
        assert t is not None and t.mode == "LOITER" and t.sysid == 1
        assert np.allclose(t.pos_ned_m, 0.0)
        res = link.arm()  # sysid 2 acks it (it hears us through the same address)
        assert res.timed_out
        assert any(c[0] == 400 for c in peer.commands)
    finally:
        link.close()
        peer.stop()


def test_an_impostor_at_another_address_is_neither_heard_nor_answered(port: int) -> None:
    """Once the autopilot's heartbeat pinned its address, a second sender claiming the
    same ids (1/1, OFFBOARD, position far away) is dropped unparsed, and nothing the link
    sends reaches it: not the setpoints, not the commands."""
    link, peer = open_pair(port)
    try:
        assert link.wait_autopilot(10.0)
        impostor = PeerAutopilot(PeerConfig(port)).start()
        try:
            with impostor.lock:
                impostor.custom_mode = modes.PX4_MODES["OFFBOARD"]
                impostor.pos = [100.0, 100.0, -10.0]
            assert wait_until(lambda: link.stats.foreign_address >= 20)
            assert link.arm().accepted
            link.send_velocity(np.array([0.5, 0.0, 0.0]))
            link.send_heartbeat(True)
            assert peer.wait_for(lambda: peer.messages("HEARTBEAT"))  # the last one sent
            t = link.telemetry()
            assert t is not None and t.mode == "LOITER" and np.allclose(t.pos_ned_m, 0.0)
            assert impostor.received == []
            assert link.stats.foreign == 0 and link.stats.repins == 0
        finally:
            impostor.stop()
    finally:
        link.close()
        peer.stop()


def test_no_ack_gives_a_timeout_result_after_the_retries(port: int) -> None:
    link, peer = open_pair(port, ack_policy="never")
    try:
        assert link.wait_autopilot(10.0)
        t0 = time.monotonic()
        res = link.arm()
        elapsed = time.monotonic() - t0
        assert res.timed_out and res.result is None and not res.accepted
        assert res.attempts == 1 + link.settings.command_retries == 4
        assert "no ACK" in res.detail
        # 4 attempts of 0.5 s: about 2 s (upper bound generous for a loaded machine)
        assert 2.0 <= elapsed < 10.0
        assert peer.wait_for(lambda: len(peer.commands) == 4)
        assert [c[1] for c in peer.commands] == [0, 1, 2, 3]  # confirmation counts resends
        assert all(c[2:] == (1, 191) for c in peer.commands)
        assert link.stats.command_timeouts == 1
    finally:
        link.close()
        peer.stop()


def test_in_progress_waits_for_the_final_ack_without_resending(port: int) -> None:
    link, peer = open_pair(port, ack_policy="in_progress", in_progress_delay_s=1.2)
    try:
        assert link.wait_autopilot(10.0)
        fut = link.arm_async()
        assert not fut.done()  # non-blocking: the loop could stream meanwhile
        res = fut.result(timeout=20)
        assert res.accepted and res.attempts == 1
        assert res.elapsed_s >= 1.2  # longer than the 0.5 s per-attempt timeout
        assert len(peer.commands) == 1
    finally:
        link.close()
        peer.stop()


def test_close_resolves_pending_commands(port: int) -> None:
    link, peer = open_pair(port, ack_policy="never")
    try:
        assert link.wait_autopilot(10.0)
        fut = link.set_mode_async("OFFBOARD")
        link.close()
        res = fut.result(timeout=5)
        assert res.timed_out and res.detail == "link closed"
        assert link.send_command_async(400, (1.0,)).result().detail == "link closed"
    finally:
        link.close()
        peer.stop()


def test_bad_transport_is_a_clear_error() -> None:
    from apf_mav.io.mavlink import LinkError

    with pytest.raises(LinkError, match=r"cannot open tcpout://127\.0\.0\.1"):
        connect_link(LinkSettings(url=f"tcp://127.0.0.1:{free_udp_port()}"))


def test_missing_serial_device_is_a_clear_error() -> None:
    from apf_mav.io.mavlink import LinkError

    # without pyserial installed the message says to install it; with it, the device is missing
    with pytest.raises(LinkError, match=r"cannot open serial:///dev/nonexistent-apf:57600: "
                                        r"(serial links need pyserial|.*No such file)"):
        connect_link(LinkSettings(url="serial:///dev/nonexistent-apf:57600"))


def test_garbage_on_the_link_is_counted_and_harmless(px4: tuple[VehicleLink, PeerAutopilot],
                                                     port: int) -> None:
    """Random bytes from the autopilot's own address (corruption on its link) are
    counted as bad data and cost nothing else; from any other address they are never
    parsed (counted ``foreign_address``)."""
    import random
    import socket

    link, peer = px4
    assert link.wait_autopilot(10.0)
    rng = random.Random(7)
    blobs = []
    for i in range(300):
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        blobs.append(b"\xfd" + blob if i % 3 == 0 else blob)  # MAVLink 2 look-alikes too
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for start in range(0, len(blobs), 50):  # in batches the socket buffer holds
            for blob in blobs[start:start + 50]:
                peer.send_raw(blob)
                s.sendto(blob, ("127.0.0.1", port))
            assert wait_until(lambda n=start + 50: link.stats.foreign_address >= n)
    assert link.stats.foreign_address == len(blobs)  # every stranger's datagram, unparsed
    assert wait_until(lambda: link.stats.bad_data >= 100)
    t0 = link.telemetry()
    assert t0 is not None
    assert wait_until(lambda: (link.telemetry() or t0).time_s > t0.time_s + 0.5)
    assert link.arm().accepted  # still hearing and answering the autopilot
    assert link.stats.parse_errors == 0


def test_udpin_port_already_in_use_is_refused(port: int) -> None:
    from apf_mav.io.mavlink import LinkError

    first = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}"))
    try:
        with pytest.raises(LinkError, match="already listening there"):
            connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}"))
    finally:
        first.close()
    connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}")).close()  # free again


def test_the_same_command_again_supersedes_the_first(port: int) -> None:
    link, peer = open_pair(port, ack_policy="never")
    try:
        assert link.wait_autopilot(10.0)
        first = link.set_mode_async("OFFBOARD")
        second = link.set_mode_async("LOITER")  # e.g. a failsafe's hold request
        res1 = first.result(timeout=5)
        assert res1.timed_out and "superseded" in res1.detail
        res2 = second.result(timeout=20)
        assert res2.timed_out and res2.attempts == 4
        sent = [(c[0], c[1]) for c in peer.commands]
        assert sent[0] == (176, 0) and len(sent) == 5  # 1 OFFBOARD + 4 LOITER attempts
    finally:
        link.close()
        peer.stop()


def test_in_progress_without_a_final_ack_times_out(port: int) -> None:
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}",
                                     in_progress_timeout_s=0.5))
    peer = PeerAutopilot(PeerConfig(port, ack_policy="in_progress",
                                    in_progress_delay_s=30.0)).start()
    try:
        assert link.wait_autopilot(10.0)
        res = link.arm()
        assert res.timed_out and "no final ACK after IN_PROGRESS" in res.detail
        assert res.attempts == 1 and len(peer.commands) == 1
    finally:
        link.close()
        peer.stop()


def test_an_autopilot_back_on_a_new_port_is_found_again(port: int) -> None:
    """The pinned autopilot falls silent (restart); after heartbeat_timeout_s a valid
    heartbeat from a new address re-pins, counted, and the link talks to the new one."""
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}",
                                     heartbeat_timeout_s=0.5))
    first = PeerAutopilot(PeerConfig(port)).start()
    try:
        assert link.wait_autopilot(10.0)
        first.stop()
        assert wait_until(lambda: not link.autopilot_alive())
        second = PeerAutopilot(PeerConfig(port)).start()
        try:
            assert wait_until(link.autopilot_alive)
            assert link.stats.repins == 1
            assert link.arm().accepted and second.armed
        finally:
            second.stop()
    finally:
        link.close()


def test_a_configured_udp_peer_is_talked_to_at_once_and_alone(port: int) -> None:
    peer = PeerAutopilot(PeerConfig(port))
    peer_port = int(peer.sock.getsockname()[1])
    link = connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}",
                                     udp_peer=f"127.0.0.1:{peer_port}"))
    impostor = PeerAutopilot(PeerConfig(port)).start()  # same ids, another address
    try:
        link.send_heartbeat(True)  # before the autopilot said anything
        peer.start()
        assert peer.wait_for(lambda: peer.messages("HEARTBEAT"))
        assert link.wait_autopilot(10.0)
        assert wait_until(lambda: link.stats.foreign_address >= 20)
        assert link.arm().accepted
        assert impostor.received == [] and link.stats.unsent_no_peer == 0
    finally:
        link.close()
        peer.stop()
        impostor.stop()
