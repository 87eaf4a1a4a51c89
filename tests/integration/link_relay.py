"""A real UDP relay between the mock autopilot and the link that can rewrite telemetry.

The autopilot sends to ``relay.port`` (its ``udpout`` link), the relay forwards every
datagram to the link's port from one socket, and the link's replies back to the
autopilot. While ``relay.position`` is set, each LOCAL_POSITION_NED is re-encoded with
those (x, y, z, vx, vy, vz), same sender ids and time_boot_ms: a faulty or hostile
autopilot-side value arriving from the autopilot's own address. Counts what it rewrote.
"""

from __future__ import annotations

import select
import socket
import threading
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class _Sink:
    def __init__(self) -> None:
        self.out = b""

    def write(self, buf: bytes) -> None:
        self.out = bytes(buf)


class CorruptingRelay:
    def __init__(self, link_port: int) -> None:
        self._ap_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ap_side.bind(("127.0.0.1", 0))
        self.port = int(self._ap_side.getsockname()[1])
        self._link_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._link_side.bind(("127.0.0.1", 0))
        self._link = ("127.0.0.1", link_port)
        self._ap: tuple[str, int] | None = None
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self._encoders: dict[tuple[int, int], Any] = {}
        self.position: tuple[float, float, float, float, float, float] | None = None
        self.rewritten = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)

    def __enter__(self) -> CorruptingRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._ap_side.close()
        self._link_side.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._ap_side, self._link_side], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self._ap_side:
                    self._ap = addr
                    self._link_side.sendto(self._rewrite(data), self._link)
                elif self._ap is not None:
                    self._ap_side.sendto(data, self._ap)

    def _rewrite(self, data: bytes) -> bytes:
        values = self.position
        if values is None:
            return data
        out = b""
        for msg in self._parser.parse_buffer(bytearray(data)) or ():
            if msg.get_type() != "LOCAL_POSITION_NED":
                out += bytes(msg.get_msgbuf())
                continue
            ids = (msg.get_srcSystem(), msg.get_srcComponent())
            if ids not in self._encoders:
                sink = _Sink()
                self._encoders[ids] = (mavlink2.MAVLink(sink, srcSystem=ids[0],
                                                        srcComponent=ids[1]), sink)
            enc, sink = self._encoders[ids]
            enc.send(enc.local_position_ned_encode(msg.time_boot_ms, *values))
            out += sink.out
            self.rewritten += 1
        return out
