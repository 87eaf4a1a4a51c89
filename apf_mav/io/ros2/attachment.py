"""The attachment rmw_zenoh puts on (and requires of) every sample, by zenoh's serializer.

rmw_zenoh_cpp 0.2.5 (``attachment_helpers.cpp``, since 0.2.4 / 0.6.0 "Change serialization
format in attachment_helpers.cpp"): ``zenoh::ext::Serializer`` of, in order, the
publisher's sequence number (int64, starting at 1), the source timestamp (int64 ns since
the UNIX epoch) and the publisher's GID (``std::array<uint8_t, 16>``, which zenoh-cpp
serializes as a sequence: a LEB128 length, 16, then the bytes): 33 bytes. Its subscriber
drops a sample without one ("Unable to obtain attachment") and, reading a malformed one,
throws inside its callback. The same bytes come from zenoh-python's ``zenoh.ext``
serializer (a tuple of ``Int64``, ``Int64``, ``bytes``), used here, never hand-packed.
"""

from __future__ import annotations

from dataclasses import dataclass

from zenoh import ZBytes
from zenoh.ext import Int64, ZDeserializeError, z_deserialize, z_serialize

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE since Iron (Jazzy, Kilted, Rolling)


@dataclass(frozen=True, slots=True)
class Attachment:
    """``sequence_number`` (from 1), ``source_timestamp_ns`` (UNIX ns), ``gid`` (16 bytes)."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise ValueError(f"a GID has {GID_SIZE} bytes, got {len(self.gid)}")
        return bytes(z_serialize((Int64(self.sequence_number),
                                  Int64(self.source_timestamp_ns), bytes(self.gid))).to_bytes())


def decode_attachment(raw: bytes | None) -> Attachment | str:
    """The attachment, or why it is not rmw_zenoh's (missing, malformed, wrong GID size)."""
    if raw is None:
        return "no attachment (rmw_zenoh's publishers always attach one)"
    try:
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], ZBytes(raw))
    except (ZDeserializeError, ValueError, TypeError) as exc:
        return f"attachment not in rmw_zenoh's format ({len(raw)} bytes: {exc})"
    if len(gid) != GID_SIZE:
        return f"attachment GID has {len(gid)} bytes (expected {GID_SIZE})"
    return Attachment(int(seq), int(stamp), bytes(gid))
