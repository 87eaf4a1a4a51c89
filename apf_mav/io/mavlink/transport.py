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
from typing import Any, Protocol

from apf_mav.io.mavlink.settings import Address, ConnectionSpec, LinkSettings
from apf_mav.io.mavlink.types import LinkError, LinkStats

log = logging.getLogger(__name__)

Chunk = tuple[bytes, Address | None]
MAX_DATAGRAM = 65535
MAX_READS = 256  # per receive() call, so one flood cannot hold the thread
RECONNECT_S = 1.0  # tcpout: one reconnect attempt per second after the autopilot left
CONNECT_TIMEOUT_S = 2.0
MAX_PENDING_BYTES = 64 * 1024  # TCP: bytes kept when the peer does not read, then drop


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
                return TcpClientTransport(spec, stats)
            case "tcpin":
                return TcpServerTransport(spec, stats)
            case "serial":
                return SerialTransport(spec, stats)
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


# --------------------------------------------------------------------------------------
# Streams (TCP, serial)
# --------------------------------------------------------------------------------------

class _Stream:
    """A connected non-blocking stream socket with a bounded pending-write buffer."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.pending = bytearray()

    def write(self, buf: bytes) -> bool:
        """False when the peer has not read for MAX_PENDING_BYTES: drop the stream."""
        self.pending += buf
        try:
            sent = self.sock.send(self.pending)
        except (BlockingIOError, InterruptedError):
            sent = 0
        del self.pending[:sent]
        return len(self.pending) <= MAX_PENDING_BYTES

    def read(self) -> bytes | None:
        """What is there (b"" if nothing); None at EOF or on a reset."""
        try:
            data = self.sock.recv(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            return None
        return data if data else None


class _StreamBase:
    datagram = False

    def __init__(self, stats: LinkStats) -> None:
        self._stats = stats
        self._stream: _Stream | None = None
        self._lock = threading.Lock()  # the stream is swapped by the receive thread

    def write(self, buf: bytes) -> None:
        with self._lock:
            stream = self._stream
            if stream is None:
                self._stats.send_errors += 1
                return
            try:
                ok = stream.write(buf)
            except OSError:
                ok = False
            if not ok:
                self._stats.send_errors += 1
                self._drop_locked("the peer stopped reading")

    def _drop_locked(self, why: str) -> None:
        if self._stream is not None:
            log.warning("MAVLink stream closed: %s", why)
            self._stream.sock.close()
            self._stream = None

    def _read(self) -> list[Chunk]:
        with self._lock:
            stream = self._stream
        if stream is None:
            return []
        out: list[Chunk] = []
        for _ in range(MAX_READS):
            data = stream.read()
            if data is None:
                with self._lock:
                    if self._stream is stream:
                        self._drop_locked("the autopilot closed the connection")
                break
            if not data:
                break
            out.append((data, None))
        return out

    def autopilot_heard(self, source: Address | None, now_s: float) -> bool:
        return True

    def source_ok(self, source: Address | None) -> bool:
        return True


class TcpClientTransport(_StreamBase):
    """tcpout: connects at once (refused -> LinkError), reconnects every RECONNECT_S."""

    def __init__(self, spec: ConnectionSpec, stats: LinkStats) -> None:
        super().__init__(stats)
        self._spec = spec
        self._last_attempt_s = time.monotonic()
        self._stream = _Stream(socket.create_connection((spec.host, spec.port),
                                                        timeout=CONNECT_TIMEOUT_S))

    def wait_readable(self, timeout_s: float) -> bool:
        with self._lock:
            stream = self._stream
        socks = [stream.sock] if stream is not None else []
        return bool(select.select(socks, [], [], timeout_s)[0])

    def receive(self) -> list[Chunk]:
        return self._read()

    def service(self, now_s: float) -> bool:
        with self._lock:
            if self._stream is not None or now_s - self._last_attempt_s < RECONNECT_S:
                return False
            self._last_attempt_s = now_s
        try:
            sock = socket.create_connection((self._spec.host, self._spec.port),
                                            timeout=CONNECT_TIMEOUT_S)
        except OSError as e:
            log.debug("reconnect to %s failed: %s", self._spec, e)
            return False
        with self._lock:
            self._stream = _Stream(sock)
        log.info("reconnected to %s", self._spec)
        return True

    def close(self) -> None:
        with self._lock:
            if self._stream is not None:
                self._stream.sock.close()
                self._stream = None


class TcpServerTransport(_StreamBase):
    """tcpin: one autopilot at a time; a second connection is closed (``foreign_address``)."""

    def __init__(self, spec: ConnectionSpec, stats: LinkStats) -> None:
        super().__init__(stats)
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listen.bind((spec.host, spec.port))
            self._listen.listen(1)
        except OSError:
            self._listen.close()
            raise
        self._listen.setblocking(False)
        self._new_stream = False

    def wait_readable(self, timeout_s: float) -> bool:
        with self._lock:
            socks = [self._listen] + ([self._stream.sock] if self._stream else [])
        return bool(select.select(socks, [], [], timeout_s)[0])

    def receive(self) -> list[Chunk]:
        self._accept()
        return self._read()

    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self._listen.accept()
            except (BlockingIOError, InterruptedError):
                return
            with self._lock:
                if self._stream is None:
                    self._stream = _Stream(sock)
                    self._new_stream = True
                    log.info("autopilot connected from %s:%d", *addr)
                    continue
            self._stats.foreign_address += 1
            sock.close()

    def service(self, now_s: float) -> bool:
        fresh, self._new_stream = self._new_stream, False
        return fresh

    def close(self) -> None:
        with self._lock:
            if self._stream is not None:
                self._stream.sock.close()
                self._stream = None
        self._listen.close()


class SerialTransport:
    """serial:///dev/...:BAUD through pyserial (non-blocking reads, 0.1 s write timeout)."""

    datagram = False

    def __init__(self, spec: ConnectionSpec, stats: LinkStats) -> None:
        try:
            import serial  # pyserial
        except ImportError as e:
            raise LinkError(f"cannot open {spec.mavsdk_url()}: serial links need pyserial "
                            f"(pip install pyserial): {e}") from e
        self._stats = stats
        self._port: Any = serial.Serial(spec.host, spec.port, timeout=0, write_timeout=0.1)

    def wait_readable(self, timeout_s: float) -> bool:
        return bool(select.select([self._port.fileno()], [], [], timeout_s)[0])

    def receive(self) -> list[Chunk]:
        data = bytes(self._port.read(4096))
        return [(data, None)] if data else []

    def write(self, buf: bytes) -> None:
        try:
            self._port.write(buf)
        except OSError:  # pyserial's SerialException (and its timeout) are OSErrors
            self._stats.send_errors += 1

    def service(self, now_s: float) -> bool:
        return False

    def autopilot_heard(self, source: Address | None, now_s: float) -> bool:
        return True

    def source_ok(self, source: Address | None) -> bool:
        return True

    def close(self) -> None:
        self._port.close()
