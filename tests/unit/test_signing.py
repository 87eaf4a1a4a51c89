"""MAVLink 2 signing: key loading, and the pymavlink 2.4.50 stream lock-out (codec level).

The lock-out is shown on plain pymavlink first (the flaw exists), then on our
SecureMAVLink (immune), with byte-exact packets made by a real pymavlink sender.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_mav.io.mavlink import signing
from apf_mav.io.mavlink.signing import SecureMAVLink, SigningKeyError

pytestmark = pytest.mark.unit

KEY = hashlib.sha256(b"apf-mav test key").digest()
WRONG = hashlib.sha256(b"attacker").digest()
DAY = 24 * 3600 * 100_000  # 10 us units


class _Sink:
    def __init__(self) -> None:
        self.buf = b""

    def write(self, b: bytes) -> None:
        self.buf = bytes(b)


def packet(key: bytes, ts: int, sysid: int = 1, compid: int = 1, link_id: int = 0,
           custom_mode: int = 393216) -> bytes:
    """One HEARTBEAT signed with ``key`` at timestamp ``ts`` by plain pymavlink."""
    sink = _Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = ts
    mav.send(mav.heartbeat_encode(2, 12, 1, custom_mode, 4))
    return sink.buf


def unsigned_packet(sysid: int = 1) -> bytes:
    sink = _Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=sysid, srcComponent=1)
    mav.send(mav.heartbeat_encode(2, 12, 1, 0, 4))
    return sink.buf


def receiver(cls: Any, now: int) -> Any:
    r = cls(None, srcSystem=1, srcComponent=191)
    r.robust_parsing = True
    r.signing.secret_key = KEY
    r.signing.sign_outgoing = False
    r.signing.timestamp = now
    return r


def feed(r: Any, buf: bytes) -> str:
    msgs = r.parse_buffer(bytearray(buf)) or []
    assert len(msgs) == 1
    return str(msgs[0].get_type())


def test_plain_pymavlink_is_blinded_by_one_forged_packet() -> None:
    """The flaw exists in the installed pymavlink (if this fails, pymavlink was fixed)."""
    now = signing.timestamp_now()
    r = receiver(mavlink2.MAVLink, now)
    assert feed(r, packet(KEY, now + 10)) == "HEARTBEAT"
    assert feed(r, packet(WRONG, now + DAY)) == "BAD_DATA"  # forged: rejected, but...
    # ...every later genuine packet of the stream is now "old": blinded for a day.
    assert feed(r, packet(KEY, now + 20)) == "BAD_DATA"
    assert feed(r, packet(KEY, now + 1000 * 100_000)) == "BAD_DATA"


def test_secure_codec_is_not_blinded() -> None:
    now = signing.timestamp_now()
    r = receiver(SecureMAVLink, now)
    assert feed(r, packet(KEY, now + 10)) == "HEARTBEAT"
    assert feed(r, packet(WRONG, now + DAY)) == "BAD_DATA"
    assert feed(r, packet(KEY, now + 20)) == "HEARTBEAT"
    assert r.signing.stream_timestamps[(0, 1, 1)] == now + 20
    assert r.signing.timestamp == now + 20  # our clock was not pushed by the forgery


def test_forged_packet_before_the_first_genuine_one() -> None:
    now = signing.timestamp_now()
    plain, ours = receiver(mavlink2.MAVLink, now), receiver(SecureMAVLink, now)
    forged, genuine = packet(WRONG, now + DAY), packet(KEY, now + 5)
    assert feed(plain, forged) == feed(ours, forged) == "BAD_DATA"
    assert feed(plain, genuine) == "BAD_DATA"
    assert feed(ours, genuine) == "HEARTBEAT"


def test_secure_codec_keeps_the_replay_rules() -> None:
    now = signing.timestamp_now()
    r = receiver(SecureMAVLink, now)
    first = packet(KEY, now + 10)
    assert feed(r, first) == "HEARTBEAT"
    assert feed(r, first) == "BAD_DATA"  # replayed
    assert feed(r, packet(KEY, now + 9)) == "BAD_DATA"  # older
    # a new stream more than a minute in our past is a replay of an old capture
    assert feed(r, packet(KEY, now - 61 * 100_000, sysid=2)) == "BAD_DATA"
    assert feed(r, packet(KEY, now - 59 * 100_000, sysid=3)) == "HEARTBEAT"
    assert feed(r, unsigned_packet()) == "BAD_DATA"  # no allow-unsigned policy


def test_allow_unsigned_by_name() -> None:
    allow = signing.allow_unsigned_by_name(["RADIO_STATUS"])
    assert allow is not None
    assert allow(None, mavlink2.MAVLINK_MSG_ID_RADIO_STATUS)
    assert not allow(None, mavlink2.MAVLINK_MSG_ID_HEARTBEAT)
    assert signing.allow_unsigned_by_name([]) is None
    with pytest.raises(SigningKeyError, match="not a MAVLink message name"):
        signing.allow_unsigned_by_name(["NO_SUCH_MESSAGE"])


def test_outgoing_packets_are_signed_and_follow_wall_time() -> None:
    sink = _Sink()
    mav = SecureMAVLink(sink, srcSystem=1, srcComponent=191)
    signing.enable_signing(mav, KEY, link_id=7)
    mav.signing.timestamp = signing.timestamp_now() - 10 * 100_000  # stale by 10 s
    before = signing.timestamp_now()
    signing.advance_clock(mav)
    mav.send(mav.heartbeat_encode(18, 8, 0, 0, 4))
    buf = sink.buf
    assert buf[0] == 0xFD and buf[2] & 0x01  # MAVLink 2, incompat flag SIGNED
    link_id, ts = signing.packet_timestamp(buf)
    assert link_id == 7
    assert ts >= before  # not 10 s behind
    assert signing.signature_of(KEY, buf) == buf[-6:]
    assert signing.signature_of(WRONG, buf) != buf[-6:]


def test_passphrase_is_sha256() -> None:
    assert signing.key_from_passphrase("abc").hex() == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
    with pytest.raises(SigningKeyError):
        signing.key_from_passphrase("")


def _write(path: Path, data: bytes, mode: int = 0o600) -> Path:
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_key_file_raw_and_hex(tmp_path: Path) -> None:
    assert signing.load_key_file(_write(tmp_path / "raw", KEY)) == KEY
    assert signing.load_key_file(_write(tmp_path / "hex", KEY.hex().encode() + b"\n")) == KEY
    assert signing.load_key(_write(tmp_path / "k", KEY), None) == KEY
    assert signing.load_key(None, None) is None


@pytest.mark.parametrize(("data", "message"), [
    (b"short", "32 raw bytes or 64 hex digits, got 5 bytes"),
    (b"z" * 64, "32 raw bytes or 64 hex digits"),
    (KEY + b"x", "got 33 bytes"),
])
def test_bad_key_files(tmp_path: Path, data: bytes, message: str) -> None:
    with pytest.raises(SigningKeyError, match=message):
        signing.load_key_file(_write(tmp_path / "k", data))


def test_key_file_readable_by_others_is_refused(tmp_path: Path) -> None:
    p = _write(tmp_path / "k", KEY, 0o644)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        signing.load_key_file(p)


def test_missing_key_file(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyError, match="cannot read it"):
        signing.load_key_file(tmp_path / "nope")


def test_key_from_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("APF_TEST_SIGNING_KEY", KEY.hex())
    assert signing.load_key(None, "APF_TEST_SIGNING_KEY") == KEY
    monkeypatch.setenv("APF_TEST_SIGNING_KEY", "not hex")
    with pytest.raises(SigningKeyError, match="environment variable APF_TEST_SIGNING_KEY"):
        signing.load_key_env("APF_TEST_SIGNING_KEY")
    monkeypatch.delenv("APF_TEST_SIGNING_KEY")
    with pytest.raises(SigningKeyError, match="is not set"):
        signing.load_key_env("APF_TEST_SIGNING_KEY")
