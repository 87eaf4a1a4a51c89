"""MAVLink 2 message signing for the pymavlink backend, without pymavlink's lock-out flaw.

The flaw (pymavlink 2.4.50, ``MAVLink.check_signature`` in every generated dialect):
the stream's timestamp is stored *before* the HMAC is verified. One forged packet (any
key, the victim stream's (link id, sysid, compid), a timestamp a day ahead) therefore
raises the stream's high-water mark, and every later genuine packet of that stream is
rejected as "old timestamp": anyone on the link can blind the receiver with one packet.
The C library (mavlink_helpers.h ``mavlink_signature_check``) verifies the signature
first; :class:`SecureMAVLink` does the same, so only a holder of the key can move a
stream's timestamp.

Key format (decided here, documented in the config):

- a key file holding exactly 32 raw bytes, or text with exactly 64 hex digits
  (surrounding whitespace ignored). The file must not be readable by group or others
  (``chmod 600``), like an ssh key;
- or an environment variable holding 64 hex digits;
- a passphrase is turned into a key as MAVProxy's ``signing setup`` and QGroundControl do:
  SHA-256 of the UTF-8 passphrase (:func:`key_from_passphrase`); write its hex to the file.

Outgoing timestamps are ``max(last + 1, now)`` in 10 us units since 2015-01-01 UTC
(the MAVLink signing spec), so a long-running link never falls behind wall time (plain
pymavlink only adds 1 per packet).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

KEY_LEN = 32
SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z
# A new stream may start at most one minute behind our clock (pymavlink and C agree).
NEW_STREAM_MAX_BEHIND = 6000 * 1000


class SigningKeyError(ValueError):
    """The signing key could not be loaded; the message says what to fix."""


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the UTF-8 passphrase (MAVProxy ``signing setup`` convention)."""
    if not passphrase:
        raise SigningKeyError("an empty passphrase is not a signing key")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_key(data: bytes, where: str) -> bytes:
    """32 raw bytes, or 64 hex digits (whitespace around ignored) -> 32-byte key."""
    if len(data) == KEY_LEN:
        return bytes(data)
    text = data.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(
        f"{where}: a signing key must be 32 raw bytes or 64 hex digits, got {len(data)} "
        "bytes; make one with `python -c 'import secrets; print(secrets.token_hex(32))'` "
        "or from a passphrase with apf_mav.io.mavlink.signing.key_from_passphrase")


def load_key_file(path: Path) -> bytes:
    """Read a key file (see the module docstring); refuse one others can read."""
    try:
        st = path.stat()
    except OSError as e:
        raise SigningKeyError(f"signing key file {path}: cannot read it ({e.strerror})") from e
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"signing key file {path}: not a regular file")
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningKeyError(
            f"signing key file {path}: permissions {stat.filemode(st.st_mode)} let group or "
            f"others read it; run `chmod 600 {path}`")
    return parse_key(path.read_bytes(), f"signing key file {path}")


def load_key_env(name: str) -> bytes:
    """Read a key (64 hex digits) from environment variable ``name``."""
    value = os.environ.get(name)
    if value is None:
        raise SigningKeyError(f"signing key environment variable {name} is not set")
    return parse_key(value.encode("utf-8"), f"signing key environment variable {name}")


def load_key(key_file: Path | None, key_env: str | None) -> bytes | None:
    """The configured key, or None when neither source is set."""
    if key_file is not None:
        return load_key_file(Path(key_file))
    if key_env is not None:
        return load_key_env(key_env)
    return None


def timestamp_now() -> int:
    """Now as a MAVLink signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((max(time.time(), SIGNING_EPOCH_UNIX_S) - SIGNING_EPOCH_UNIX_S) * 100_000)


def signature_of(key: bytes, msgbuf: bytes | bytearray) -> bytes:
    """First 6 bytes of SHA-256(key + header + payload + CRC + link id + timestamp);
    ``msgbuf`` is the whole signed packet (its last 6 bytes, the signature, are skipped)."""
    h = hashlib.sha256()
    h.update(key)
    h.update(msgbuf[:-6])
    return h.digest()[:6]


def packet_timestamp(msgbuf: bytes | bytearray) -> tuple[int, int]:
    """(link_id, timestamp) of a signed packet."""
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    return link_id, timestamp


class SecureMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 (ardupilotmega) codec with the signature checked first.

    ``check_signature`` verifies the HMAC (constant-time compare) before it looks at or
    stores the stream timestamp; the timestamp rules are otherwise pymavlink's (strictly
    increasing per (link id, sysid, compid); a new stream no more than one minute behind
    our clock).
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        if key is None:
            return False
        if not hmac.compare_digest(signature_of(key, msgbuf), bytes(msgbuf[-6:])):
            return False  # forged or corrupt: touches no state
        link_id, timestamp = packet_timestamp(msgbuf)
        stream_key = (link_id, srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream_key)
        if last is not None:
            if timestamp <= last:
                return False  # replay
        elif timestamp + NEW_STREAM_MAX_BEHIND < self.signing.timestamp:
            return False  # a "new" stream from the past: a replay of an old capture
        self.signing.stream_timestamps[stream_key] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True

    def discard_partial(self) -> None:
        """Forget a partial packet held from earlier input.

        For datagram links (UDP): a MAVLink packet never spans two datagrams (PX4,
        ArduPilot, MAVSDK and mavlink-router send whole packets), so each datagram is
        parsed from a clean state and a truncated packet in one datagram cannot swallow
        the next datagram's bytes. For stream links: after a reconnect. (Resets the
        generated parser's own buffer fields; this class is our subclass of it.)
        """
        self.buf = bytearray()
        self.buf_index = 0
        self.expected_length = mavlink2.HEADER_LEN_V1 + 2


UnsignedCallback = Callable[[Any, int], bool]


_MESSAGE_IDS = {cls.msgname: msg_id for msg_id, cls in mavlink2.mavlink_map.items()}


def allow_unsigned_by_name(names: Iterable[str]) -> UnsignedCallback | None:
    """pymavlink ``allow_unsigned_callback`` accepting only the named message types."""
    ids = set()
    for name in names:
        if name not in _MESSAGE_IDS:
            raise SigningKeyError(f"accept_unsigned: {name!r} is not a MAVLink message name")
        ids.add(_MESSAGE_IDS[name])
    if not ids:
        return None
    frozen = frozenset(ids)

    def allow(_mav: Any, msg_id: int) -> bool:
        return msg_id in frozen

    return allow


def enable_signing(mav: mavlink2.MAVLink, key: bytes, link_id: int,
                   accept_unsigned: Iterable[str] = ()) -> None:
    """Sign everything ``mav`` sends and verify what it receives (pymavlink's fields)."""
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"a signing key is {KEY_LEN} bytes, got {len(key)}")
    mav.signing.secret_key = bytes(key)
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = allow_unsigned_by_name(accept_unsigned)
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp_now()


def advance_clock(mav: mavlink2.MAVLink) -> None:
    """Before signing a packet: our timestamp = max(current, now) (then pymavlink adds 1)."""
    if mav.signing.sign_outgoing:
        mav.signing.timestamp = max(mav.signing.timestamp, timestamp_now())
