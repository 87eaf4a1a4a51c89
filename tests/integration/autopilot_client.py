"""A small pymavlink client for the mock-autopilot tests (a real client, not a mock).

It listens with ``udpin:127.0.0.1:PORT`` (the autopilot's ``udpout`` link sends there),
keeps the latest message of each type, and can stream setpoints from a thread the way a
companion does.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from apf_mav.io.mavlink import protocol as modes

CLIENT_SYSID, CLIENT_COMPID = 245, 190


class ApClient:
    """pymavlink connection to one mock autopilot (sysid/compid pinned to 1/1)."""

    def __init__(self, port: int, *, target: tuple[int, int] = (1, 1)) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=CLIENT_SYSID,
            source_component=CLIENT_COMPID)
        self.target = target
        self.latest: dict[str, Any] = {}
        self.statustexts: list[str] = []
        self._send_lock = threading.Lock()
        self.heartbeat = self.wait("HEARTBEAT", timeout=10.0)

    def close(self) -> None:
        self.conn.close()

    def _recv(self, timeout: float) -> Any:
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is None:
            return None
        if msg.get_srcSystem() != self.target[0] or msg.get_type() == "BAD_DATA":
            return None
        self.latest[msg.get_type()] = msg
        if msg.get_type() == "STATUSTEXT":
            self.statustexts.append(msg.text)
        return msg

    def wait(self, msg_type: str, cond: Callable[[Any], bool] = lambda m: True,
             timeout: float = 5.0) -> Any:
        """The next ``msg_type`` message satisfying ``cond``; AssertionError on timeout."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self._recv(min(left, 0.2))
            if msg is not None and msg.get_type() == msg_type and cond(msg):
                return msg
        raise AssertionError(f"no {msg_type} matching the condition within {timeout} s")

    def send(self, method: str, *args: Any) -> None:
        with self._send_lock:
            getattr(self.conn.mav, method)(*args)

    def command(self, command: int, *params: float, timeout: float = 5.0) -> int:
        """COMMAND_LONG; returns the COMMAND_ACK result."""
        p = [*params, *[0.0] * (7 - len(params))]
        self.send("command_long_send", *self.target, command, 0, *p)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == command, timeout)
        return int(ack.result)

    def arm(self) -> int:
        return self.command(400, 1.0)

    def set_mode_px4(self, main: int, sub: int = 0) -> int:
        return self.command(176, float(modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), main, sub)

    def set_mode_ap(self, number: int) -> int:
        return self.command(176, float(modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), number)

    def setpoint(self, vel: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
                 mask: int = modes.MASK_VELOCITY, frame: int = modes.MAV_FRAME_LOCAL_NED,
                 pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 acc: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw: float = 0.0) -> None:
        self.send("set_position_target_local_ned_send", 0, *self.target, frame, mask,
                  *pos, *vel, *acc, yaw, 0.0)

    @contextmanager
    def stream(self, vel: tuple[float, float, float], rate_hz: float = 20.0,
               **kw: Any) -> Iterator[dict[str, float]]:
        """Send the setpoint at ``rate_hz`` from a thread; yields {'last_sent': t}."""
        state = {"last_sent": 0.0}
        stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                self.setpoint(vel, **kw)
                state["last_sent"] = time.monotonic()
                stop.wait(1.0 / rate_hz)

        t = threading.Thread(target=run, daemon=True)
        t.start()
        try:
            yield state
        finally:
            stop.set()
            t.join(2.0)

    def mode_after_next_heartbeat(self, timeout: float = 5.0) -> str:
        self.wait("HEARTBEAT", timeout=timeout)
        return str(self.conn.flightmode)

    def wait_mode(self, name: str, timeout: float = 5.0) -> Any:
        return self.wait("HEARTBEAT", lambda m: mavutil.mode_string_v10(m) == name, timeout)

    def drain(self) -> None:
        """Read everything already queued (so the next wait sees fresh messages)."""
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_srcSystem() == self.target[0]:
                self.latest[msg.get_type()] = msg
                if msg.get_type() == "STATUSTEXT":
                    self.statustexts.append(msg.text)

    def position(self, timeout: float = 5.0) -> Any:
        """A LOCAL_POSITION_NED sent after this call (older queued ones are skipped)."""
        self.drain()
        return self.wait("LOCAL_POSITION_NED", timeout=timeout)

    def set_param(self, name: str, value: float, ptype: int = 9) -> Any:
        self.send("param_set_send", *self.target, name.encode(), value, ptype)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name)

    def set_rate(self, msg_id: int, hz: float) -> int:
        return self.command(511, float(msg_id), 1e6 / hz)
