"""A small real MAVLink 2 peer that plays an autopilot, for the link's tests.

Not a mock: a real pymavlink endpoint on a real UDP socket, sending to the link's port
the way PX4 SITL sends to 14540 (``udpout`` from the peer's side), with plain pymavlink's
codec (and plain pymavlink signing when given a key). It records every packet it gets
(raw bytes and decoded), integrates the last velocity setpoint while in the offboard
mode, and answers commands by a policy: ``accept``, ``never`` (no ACK), ``in_progress``
(IN_PROGRESS, then ACCEPTED after ``in_progress_delay_s``).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_mav.io.mavlink import protocol as modes


@dataclass
class Received:
    raw: bytes
    msg: Any
    t: float


@dataclass
class PeerConfig:
    dest_port: int
    dialect: str = "px4"
    vehicle: str = "multicopter"
    sysid: int = 1
    compid: int = 1
    key: bytes | None = None
    link_id: int = 0
    ack_policy: str = "accept"
    in_progress_delay_s: float = 0.3
    rate_hz: float = 20.0
    extra_sysid: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class PeerAutopilot:
    def __init__(self, cfg: PeerConfig) -> None:
        self.cfg = cfg
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", cfg.dest_port)
        self.mav = mavlink2.MAVLink(self, srcSystem=cfg.sysid, srcComponent=cfg.compid)
        self.mav.robust_parsing = True
        self.mav2 = (None if cfg.extra_sysid is None
                     else mavlink2.MAVLink(self, srcSystem=cfg.extra_sysid, srcComponent=1))
        if cfg.key is not None:
            self.mav.signing.secret_key = cfg.key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = cfg.link_id
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.lock = threading.RLock()
        self.received: list[Received] = []
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.armed = False
        offb = modes.OFFBOARD_MODE["px4" if cfg.dialect == "px4" else "ardupilot"]
        self.table = modes.mode_table(cfg.dialect, cfg.vehicle)
        self.offboard_mode = self.table[offb]
        self.custom_mode = self.table["LOITER"]
        self.commands: list[tuple[int, int, int, int]] = []  # (cmd, confirmation, sys, comp)
        self.requests: list[int] = []  # message ids asked for with MAV_CMD_REQUEST_MESSAGE
        self._later: list[tuple[float, Any]] = []
        self.changed = threading.Condition(self.lock)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="peer", daemon=True)

    # pymavlink "file" interface
    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.dest)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def start(self) -> PeerAutopilot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()

    def __enter__(self) -> PeerAutopilot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        period = 1.0 / self.cfg.rate_hz
        next_t = time.monotonic()
        last = next_t
        while not self._stop.is_set():
            timeout = max(0.0, next_t - time.monotonic())
            if select.select([self.sock], [], [], timeout)[0]:
                data, _addr = self.sock.recvfrom(65535)
                for m in self.mav.parse_buffer(bytearray(data)) or ():
                    self._on_msg(data, m)
            now = time.monotonic()
            self._run_later(now)
            if now >= next_t:
                with self.lock:
                    if self.custom_mode == self.offboard_mode:
                        for i in range(3):
                            self.pos[i] += self.vel[i] * (now - last)
                last = now
                next_t += period
                self._send_state()

    def _run_later(self, now: float) -> None:
        due = [f for t, f in self._later if t <= now]
        self._later = [(t, f) for t, f in self._later if t > now]
        for f in due:
            f()

    def _send_state(self) -> None:
        with self.lock:
            base = modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                modes.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            mav_type = 2 if self.cfg.vehicle == "multicopter" else 10
            autopilot = (modes.MAV_AUTOPILOT_PX4 if self.cfg.dialect == "px4"
                         else modes.MAV_AUTOPILOT_ARDUPILOTMEGA)
            hb = self.mav.heartbeat_encode(mav_type, autopilot, base, self.custom_mode, 4)
            pos = self.mav.local_position_ned_encode(int(time.monotonic() * 1000) & 0xFFFFFFFF,
                                                     *self.pos, *self.vel)
            ext = self.mav.extended_sys_state_encode(0, 2 if self.armed else 1)
        for m in (hb, pos, ext):
            self.mav.send(m)
        if self.mav2 is not None:
            self.mav2.send(self.mav2.heartbeat_encode(
                2, modes.MAV_AUTOPILOT_PX4, modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                modes.PX4_MODES["OFFBOARD"], 4))
            self.mav2.send(self.mav2.local_position_ned_encode(
                int(time.monotonic() * 1000) & 0xFFFFFFFF, 100.0, 100.0, -10.0, 0.0, 0.0, 0.0))

    def _on_msg(self, raw: bytes, m: Any) -> None:
        with self.lock:
            self.received.append(Received(bytes(m.get_msgbuf()), m, time.monotonic()))
            self.changed.notify_all()
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            with self.lock:
                self.vel = [m.vx, m.vy, m.vz]
        elif m.get_type() == "COMMAND_LONG":
            self._on_command(m)

    def _on_command(self, m: Any) -> None:
        src = (m.get_srcSystem(), m.get_srcComponent())
        if m.command == 512:  # MAV_CMD_REQUEST_MESSAGE (the link asks for its origin)
            with self.lock:
                self.requests.append(int(m.param1))
            return  # this peer has no such message to give
        with self.lock:
            self.commands.append((m.command, m.confirmation, *src))
        if self.mav2 is not None:
            self.mav2.send(self.mav2.command_ack_encode(m.command, 0, 0, 0, *src))
        if self.cfg.ack_policy == "never":
            return
        if self.cfg.ack_policy == "in_progress":
            self._ack(m, 5, src)
            self._later.append((time.monotonic() + self.cfg.in_progress_delay_s,
                                lambda: self._apply_and_ack(m, src)))
            return
        self._apply_and_ack(m, src)

    def _apply_and_ack(self, m: Any, src: tuple[int, int]) -> None:
        with self.lock:
            if m.command == 400:
                self.armed = m.param1 == 1.0
            elif m.command == 176:
                if self.cfg.dialect == "px4":
                    self.custom_mode = modes.px4_custom_mode(int(m.param2), int(m.param3))
                else:
                    self.custom_mode = int(m.param2)
        self._ack(m, 0, src)

    def _ack(self, m: Any, result: int, src: tuple[int, int]) -> None:
        self.mav.send(self.mav.command_ack_encode(m.command, result, 0, 0, *src))

    # helpers for tests
    def messages(self, mtype: str) -> list[Received]:
        with self.lock:
            return [r for r in self.received if r.msg.get_type() == mtype]

    def wait_for(self, pred: Any, timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.changed.wait(min(left, 0.1))
            return True


def wait_until(cond: Any, timeout_s: float = 10.0, poll_s: float = 0.02) -> bool:
    """Poll ``cond()`` until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(poll_s)
    return bool(cond())
