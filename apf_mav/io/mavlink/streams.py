"""Stream transports of the pymavlink backend: TCP client (tcpout), TCP server (tcpin),
serial (pyserial). See :mod:`apf_mav.io.mavlink.transport` for the contract; streams
have no source address (``source`` is None) and are parsed as one byte stream.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from typing import Any

from apf_mav.io.mavlink.settings import Address, ConnectionSpec
from apf_mav.io.mavlink.types import LinkError, LinkStats

log = logging.getLogger(__name__)

Chunk = tuple[bytes, Address | None]
MAX_READ = 65535
MAX_READS = 256  # per receive() call, so one flood cannot hold the thread
RECONNECT_S = 1.0  # tcpout: one reconnect attempt per second after the autopilot left
CONNECT_TIMEOUT_S = 2.0
MAX_PENDING_BYTES = 64 * 1024  # TCP: bytes kept when the peer does not read, then drop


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
            data = self.sock.recv(MAX_READ)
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
