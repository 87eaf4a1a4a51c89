"""MAVLink 2 signing on the pymavlink link, over real UDP against real pymavlink peers.

- what the link sends is signed (incompat flag, link id, signature verified here with the
  key, independently of the link's code);
- unsigned or wrongly signed traffic does not count for telemetry, liveness or ACKs, and
  does not pin the autopilot's address: the link never talks to an unsigned peer;
- one forged packet with a timestamp a day ahead blinds plain pymavlink 2.4.50 to the
  autopilot's stream, and does not blind our link (same packet; both then receive the
  same genuine stream, and only ours still accepts it).
"""

from __future__ import annotations

import hashlib
import os
import select
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import free_udp_port
from link_peer import PeerAutopilot, PeerConfig
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_mav.io.mavlink import LinkSettings, VehicleLink, connect_link, signing
from apf_mav.io.mavlink import protocol as modes

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

KEY = hashlib.sha256(b"apf-mav signing test").digest()
WRONG = hashlib.sha256(b"not the key").digest()
DAY = 24 * 3600 * 100_000


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    p = tmp_path / "signing.key"
    p.write_text(KEY.hex() + "\n")
    os.chmod(p, 0o600)
    return p


def signed_link(port: int, key_file: Path, **extra: object) -> VehicleLink:
    return connect_link(LinkSettings(url=f"udpin://127.0.0.1:{port}", signing_key_file=key_file,
                                     link_id=5, **extra))  # type: ignore[arg-type]


@pytest.fixture
def pair(key_file: Path) -> Iterator[tuple[VehicleLink, PeerAutopilot, int]]:
    port = free_udp_port()
    link = signed_link(port, key_file)
    peer = PeerAutopilot(PeerConfig(port, key=KEY)).start()
    try:
        yield link, peer, port
    finally:
        link.close()
        peer.stop()


def wait_until(cond, timeout_s: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_everything_sent_is_signed(pair: tuple[VehicleLink, PeerAutopilot, int]) -> None:
    link, peer, _ = pair
    assert link.wait_autopilot(10.0)
    assert link.arm().accepted  # the peer (plain pymavlink, same key) accepted it signed
    link.send_velocity(np.array([0.5, 0.0, 0.0]))
    link.send_heartbeat(True)
    assert peer.wait_for(lambda: peer.messages("HEARTBEAT")
                         and peer.messages("SET_POSITION_TARGET_LOCAL_NED"))
    stamps = []
    for r in peer.received:
        raw = r.raw
        assert raw[0] == 0xFD and raw[2] & 0x01, r.msg.get_type()  # MAVLink 2, signed
        link_id, ts = signing.packet_timestamp(raw)
        assert link_id == 5
        assert signing.signature_of(KEY, raw) == raw[-6:]
        assert signing.signature_of(WRONG, raw) != raw[-6:]
        assert r.msg.get_signed()
        stamps.append(ts)
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert link.stats.signed_ok > 0


def test_unsigned_autopilot_is_not_heard(key_file: Path) -> None:
    """No telemetry, no liveness, no ACK from an unsigned (or unkeyed) autopilot, and no
    packet sent to it: an unsigned heartbeat does not pin the address the link talks to."""
    port = free_udp_port()
    link = signed_link(port, key_file, command_timeout_s=0.2, command_retries=1)
    peer = PeerAutopilot(PeerConfig(port)).start()  # unsigned, acks everything
    try:
        assert wait_until(lambda: link.stats.unsigned_rejected >= 20)
        assert link.telemetry() is None and not link.autopilot_alive()
        res = link.arm()
        assert res.timed_out and res.attempts == 2
        link.send_velocity(np.zeros(3))
        assert link.stats.unsent_no_peer == 3  # 2 command attempts + 1 setpoint
        assert peer.received == [] and not peer.armed
    finally:
        link.close()
        peer.stop()


def test_wrong_key_autopilot_is_not_heard(key_file: Path) -> None:
    port = free_udp_port()
    link = signed_link(port, key_file)
    peer = PeerAutopilot(PeerConfig(port, key=WRONG)).start()
    try:
        assert wait_until(lambda: link.stats.signed_bad >= 20)
        assert link.telemetry() is None and not link.autopilot_alive()
    finally:
        link.close()
        peer.stop()


def test_unsigned_heartbeat_accepted_by_policy_is_not_liveness(key_file: Path) -> None:
    port = free_udp_port()
    link = signed_link(port, key_file, accept_unsigned=("HEARTBEAT",))
    peer = PeerAutopilot(PeerConfig(port)).start()
    try:
        assert wait_until(lambda: link.stats.unsigned_accepted >= 10)
        assert link.stats.unsigned_rejected > 0  # positions etc. still refused
        assert link.telemetry() is None and not link.autopilot_alive()
    finally:
        link.close()
        peer.stop()


class PlainReceiver:
    """Plain pymavlink 2.4.50 with signing on (what mavutil.setup_signing sets up)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.mav.signing.secret_key = KEY
        self.mav.signing.sign_outgoing = False
        self.mav.signing.timestamp = signing.timestamp_now()
        self.good_heartbeats: list[float] = []
        self.datagrams: list[float] = []
        self.first_bad_signature: float | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if select.select([self.sock], [], [], 0.05)[0]:
                data = self.sock.recv(65535)
                now = time.monotonic()
                self.datagrams.append(now)
                for m in self.mav.parse_buffer(bytearray(data)) or ():
                    if m.get_type() == "HEARTBEAT" and m.get_signed():
                        self.good_heartbeats.append(now)
                    elif m.get_type() == "BAD_DATA" and self.first_bad_signature is None:
                        self.first_bad_signature = now

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=5)
        self.sock.close()


def forged_heartbeat() -> bytes:
    """Wrong key, the autopilot's stream (link 0, 1/1), timestamp a day ahead."""
    out: list[bytes] = []

    class Sink:
        def write(self, b: bytes) -> None:
            out.append(bytes(b))

    mav = mavlink2.MAVLink(Sink(), srcSystem=1, srcComponent=1)
    mav.signing.secret_key = WRONG
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = signing.timestamp_now() + DAY
    mav.send(mav.heartbeat_encode(2, 12, 1, 0, 4))
    return out[0]


def test_forged_future_timestamp_blinds_plain_pymavlink_not_us(
        pair: tuple[VehicleLink, PeerAutopilot, int]) -> None:
    """The forged packet reaches our parser from the autopilot's own address (an on-path
    forger), the plain receiver's from anywhere (it pins nothing). Afterwards both are
    sent the same genuine signed stream: plain pymavlink accepts none of it, we accept it
    all. Counts, not rates: nothing here depends on how fast the machine is."""
    link, peer, _port = pair
    plain = PlainReceiver()
    peer2 = PeerAutopilot(PeerConfig(plain.port, key=KEY)).start()  # same key, same stream
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert link.wait_autopilot(10.0)
        assert wait_until(lambda: len(plain.good_heartbeats) >= 5)
        bad_before = link.stats.signed_bad
        forged = forged_heartbeat()
        peer.send_raw(forged)
        attacker.sendto(forged, ("127.0.0.1", plain.port))
        assert wait_until(lambda: link.stats.signed_bad > bad_before)
        assert wait_until(lambda: plain.first_bad_signature is not None)
        t_plain = plain.first_bad_signature
        assert t_plain is not None
        ours_before = link.stats.signed_ok
        t_ours = time.monotonic()
        # ten genuine packets each way after the forgery (peer2 sends 3 a period)
        assert wait_until(lambda: sum(t > t_plain for t in plain.datagrams) >= 10
                          and link.stats.signed_ok >= ours_before + 10)
        assert [t for t in plain.good_heartbeats if t > t_plain] == []  # blinded
        tel = link.telemetry()
        assert tel is not None and link.autopilot_alive()
        assert time.monotonic() - tel.heartbeat_age_s > t_ours  # a heartbeat since then
        assert time.monotonic() - tel.position_age_s > t_ours  # and a position
    finally:
        attacker.close()
        peer2.stop()
        plain.close()


def _unsigned(build) -> bytes:  # type: ignore[no-untyped-def]
    out: list[bytes] = []

    class Sink:
        def write(self, b: bytes) -> None:
            out.append(bytes(b))

    mav = mavlink2.MAVLink(Sink(), srcSystem=1, srcComponent=1)
    mav.send(build(mav))
    return out[0]


def test_unsigned_spoofs_from_the_autopilots_address_change_nothing(key_file: Path) -> None:
    """Issue 12.12's attack with signing on: a HEARTBEAT claiming POSCTL and an ACK for
    our arm, unsigned, arrive from the autopilot's own address (an on-path forger, or
    a spoofed source address). Neither counts: the mode stays, the arm times out."""
    port = free_udp_port()
    link = signed_link(port, key_file, command_timeout_s=0.2, command_retries=1)
    peer = PeerAutopilot(PeerConfig(port, key=KEY, ack_policy="never")).start()
    try:
        assert link.wait_autopilot(10.0)
        assert link.telemetry().mode == "LOITER"  # type: ignore[union-attr]
        fut = link.arm_async()
        rejected = link.stats.unsigned_rejected
        posctl = modes.PX4_MODES["POSCTL"]
        peer.send_raw(_unsigned(lambda m: m.heartbeat_encode(2, 12, 1, posctl, 4)))
        peer.send_raw(_unsigned(lambda m: m.command_ack_encode(400, 0, 0, 0, 1, 191)))
        assert wait_until(lambda: link.stats.unsigned_rejected >= rejected + 2)
        assert fut.result(timeout=10).timed_out
        t0 = time.monotonic()
        assert wait_until(lambda: time.monotonic() - link.telemetry().heartbeat_age_s > t0)  # type: ignore[union-attr]
        assert link.telemetry().mode == "LOITER"  # type: ignore[union-attr]
    finally:
        link.close()
        peer.stop()
