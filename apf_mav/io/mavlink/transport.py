"""Byte transports under the pymavlink backend's parser: UDP, TCP client/server, serial.

Our own, small, because pymavlink's ``mavutil`` cannot be made safe from outside: its
``udpin`` adds every source address to a set on the receive thread while the send path
iterates that set (``RuntimeError: Set changed size during iteration`` once datagrams
come from many new source ports), and it sends every packet to every address that ever
sent it one byte. Here:

- **Who the link talks to (UDP).** ``udpout://HOST:PORT`` and ``udpin`` with
  ``udp_peer`` name the peer: the link sends only there and hears only datagrams from
  there. A plain ``udpin`` learns the peer from the first *valid heartbeat of the pinned
  autopilot* (right sysid/compid, signed when signing is on): until then it sends
  nothing (counted ``unsent_no_peer``), afterwards it hears only that address (others
  counted ``foreign_address``, never parsed) while the autopilot is alive. If it falls
  silent for ``heartbeat_timeout_s``, a valid heartbeat from a new address re-pins
  (counted ``repins``): an autopilot that restarted on a new port is found again, and a
  stranger cannot take over a live one.
- **Thread safety.** The peer is one tuple swapped under a lock; the send path reads it
  once per packet. Receiving is done by the link's receive thread only; sending by any
  thread under the link's send lock.
- **Never blocks the loop.** Sockets are non-blocking; a TCP write that would block
  keeps the rest (bounded) for the next write, and drops the connection past the bound.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from typing import Protocol

from apf_mav.io.mavlink import streams
from apf_mav.io.mavlink.settings import Address, ConnectionSpec, LinkSettings
from apf_mav.io.mavlink.types import LinkError, LinkStats

log = logging.getLogger(__name__)

Chunk = streams.Chunk
MAX_DATAGRAM = 65535
MAX_READS = streams.MAX_READS


class Transport(Protocol):
    """What the receive thread and the send path need from a transport."""

    datagram: bool  # True: each chunk is parsed on its own (UDP)

    def wait_readable(self, timeout_s: float) -> bool: ...
    def receive(self) -> list[Chunk]: ...
    def write(self, buf: bytes) -> None: ...
    def service(self, now_s: float) -> bool:
        """Periodic upkeep (reconnect); True when a new stream began (reset the parser)."""
        ...
    def autopilot_heard(self, source: Address | None, now_s: float) -> bool:
        """A valid heartbeat of the pinned autopilot came from ``source``: True if that
        is (now) the peer; False (counted) if it is a stranger while the peer is alive."""
        ...
    def source_ok(self, source: Address | None) -> bool: ...
    def close(self) -> None: ...


def open_transport(settings: LinkSettings, stats: LinkStats) -> Transport:
    """The transport for ``settings.connection``; LinkError saying why it cannot open."""
    spec = settings.connection
    try:
        match spec.scheme:
            case "udpin" | "udpout":
                return UdpTransport(spec, settings.peer, stats, settings.heartbeat_timeout_s)
            case "tcpout":
                return streams.TcpClientTransport(spec, stats)
            case "tcpin":
                return streams.TcpServerTransport(spec, stats)
            case "serial":
                return streams.SerialTransport(spec, stats)
    except OSError as e:
        hint = (" (another companion or ground station already listening there?)"
                if spec.scheme == "udpin" else "")
        raise LinkError(f"cannot open {spec.mavsdk_url()}: {e.strerror or e}{hint}") from e
    raise LinkError(f"unsupported scheme {spec.scheme!r}")  # unreachable: Scheme is closed


def _resolve(host: str, port: int) -> Address:
    return socket.gethostbyname(host), port


# --------------------------------------------------------------------------------------
# UDP
# --------------------------------------------------------------------------------------

class UdpTransport:
    """udpin (bound to the URL's address, no SO_REUSEADDR: a second listener on the same
    port is refused) or udpout (ephemeral port, peer = the URL's address)."""

    datagram = True

    def __init__(self, spec: ConnectionSpec, peer: Address | None, stats: LinkStats,
                 repin_after_s: float) -> None:
        self._stats = stats
        self._repin_after_s = repin_after_s
        self._lock = threading.Lock()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if spec.scheme == "udpin":
                self._sock.bind((spec.host, spec.port))
                fixed = None if peer is None else _resolve(*peer)
            else:
                fixed = _resolve(spec.host, spec.port)
                self._sock.bind(("0.0.0.0", 0))
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self._fixed = fixed is not None
        self._peer: Address | None = fixed
        self._peer_heard_s: float | None = None

    @property
    def peer(self) -> Address | None:
        return self._peer

    def _open_to_anyone(self, now_s: float) -> bool:
        """Parse datagrams from any address: no peer yet, or a learned one fell silent."""
        if self._peer is None:
            return True
        if self._fixed:
            return False
        return self._peer_heard_s is None or now_s - self._peer_heard_s > self._repin_after_s

    def wait_readable(self, timeout_s: float) -> bool:
        return bool(select.select([self._sock], [], [], timeout_s)[0])

    def receive(self) -> list[Chunk]:
        out: list[Chunk] = []
        with self._lock:
            peer, open_ = self._peer, self._open_to_anyone(time.monotonic())
        for _ in range(MAX_READS):
            try:
                data, source = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP unreachable from an earlier sendto
                continue
            src = (str(source[0]), int(source[1]))
            if not open_ and src != peer:
                self._stats.foreign_address += 1
                continue
            out.append((data, src))
        return out

    def source_ok(self, source: Address | None) -> bool:
        """May a (non-heartbeat) message from ``source`` update the autopilot's state?"""
        with self._lock:
            return self._peer is None or source == self._peer

    def autopilot_heard(self, source: Address | None, now_s: float) -> bool:
        """Pin to ``source`` (or re-pin when the pinned address has been silent)."""
        if source is None:
            return False
        with self._lock:
            if source == self._peer:
                self._peer_heard_s = now_s
                return True
            if self._peer is None:
                log.info("autopilot heard at %s:%d: the link talks to it only", *source)
            elif self._open_to_anyone(now_s):
                self._stats.repins += 1
                log.warning("autopilot silent at %s:%d, now heard at %s:%d: re-pinned",
                            *self._peer, *source)
            else:
                self._stats.foreign_address += 1
                return False
            self._peer, self._peer_heard_s = source, now_s
            return True

    def write(self, buf: bytes) -> None:
        peer = self._peer
        if peer is None:
            self._stats.unsent_no_peer += 1
            return
        try:
            self._sock.sendto(buf, peer)
        except OSError:
            self._stats.send_errors += 1

    def service(self, now_s: float) -> bool:
        return False

    def close(self) -> None:
        self._sock.close()
