"""The simulated link's messages, the link side's memory (what it heard, and the telemetry
made from it) and its clocks (``sitl/simlink.py``)."""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from apf_mav.io.mavlink import protocol as modes
from apf_mav.io.mavlink.types import CommandResult, GeoOrigin, Telemetry, origin_fields
from sitl.dynamics import Vec
from sitl.telemetry import Snapshot


@dataclass(frozen=True, slots=True)
class Setpoint:
    mask: int
    vel: Vec
    acc: Vec
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Command:
    command: int
    params: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Ack:
    command: int
    result: int


@dataclass(frozen=True, slots=True)
class Stream:
    name: str
    snap: Snapshot


@dataclass(slots=True)
class Pending:
    future: Future[CommandResult]
    params: tuple[float, ...]
    first_s: float
    sent_s: float
    attempts: int


class PendingCommands:
    """The link side's outstanding commands, one per command id (the pymavlink backend's
    rules: resent after the timeout up to the retries, superseded by the same id)."""

    def __init__(self) -> None:
        self._pending: dict[int, Pending] = {}

    def submit(self, command: int, params: tuple[float, ...], now_s: float,
               ) -> Future[CommandResult]:
        old = self._pending.pop(command, None)
        if old is not None:
            old.future.set_result(CommandResult(command, None, old.attempts,
                                                now_s - old.first_s, "superseded"))
        fut: Future[CommandResult] = Future()
        self._pending[command] = Pending(fut, params, now_s, now_s, 1)
        return fut

    def on_ack(self, ack: Ack, now_s: float) -> None:
        p = self._pending.pop(ack.command, None)
        if p is not None:
            p.future.set_result(CommandResult(ack.command, ack.result, p.attempts,
                                              now_s - p.first_s))

    def poll(self, now_s: float, timeout_s: float, retries: int) -> tuple[list[Command], int]:
        """(commands to send again, commands that timed out for good)."""
        resend, timeouts = [], 0
        for command, p in list(self._pending.items()):
            if now_s - p.sent_s < timeout_s:
                continue
            if p.attempts > retries:
                del self._pending[command]
                timeouts += 1
                p.future.set_result(CommandResult(command, None, p.attempts,
                                                  now_s - p.first_s, "no ACK"))
                continue
            p.attempts += 1
            p.sent_s = now_s
            resend.append(Command(command, p.params))
        return resend, timeouts

    def close(self, now_s: float) -> None:
        for command, p in self._pending.items():
            p.future.set_result(CommandResult(command, None, p.attempts, now_s - p.first_s,
                                              "link closed"))
        self._pending.clear()


@dataclass(slots=True)
class Heard:
    """What the link side has heard (as a backend's LinkState)."""

    hb_s: float | None = None
    custom_mode: int = 0
    mode: str = ""
    armed: bool = False
    autopilot: int = 0
    pos_s: float | None = None
    boot_s: float | None = None
    pos: Vec | None = None
    vel: Vec | None = None
    landed: bool | None = None
    home_alt_m: float | None = None
    origin: GeoOrigin | None = None
    yaw_rad: float | None = None

    def hear(self, name: str, s: Snapshot, now_s: float, t0_s: float) -> None:
        """Take in the stream message ``name`` of the snapshot ``s``, heard at ``now_s``
        (the link's clock; the autopilot's time 0 is ``t0_s`` on it)."""
        if name == "HEARTBEAT":
            self.hb_s, self.custom_mode, self.mode, self.armed = (now_s, s.custom_mode, s.mode,
                                                                  s.armed)
            self.autopilot = s.autopilot_id
        elif name == "LOCAL_POSITION_NED":  # time_s: when the autopilot took the sample
            offset = np.zeros(3) if s.offset_ned_m is None else s.offset_ned_m
            self.pos_s, self.boot_s, self.pos, self.vel = (min(t0_s + s.time_s, now_s),
                                                           s.time_s, s.pos_ned_m + offset,
                                                           s.vel_ned_m_s)
        elif name == "EXTENDED_SYS_STATE":
            self.landed = modes.landed_of(s.landed_state)
        elif name == "HOME_POSITION":
            self.home_alt_m = s.home[2]
        elif name == "GPS_GLOBAL_ORIGIN":
            self.origin = GeoOrigin(*s.origin)
        elif name == "ATTITUDE":
            self.yaw_rad = s.yaw_rad

    def telemetry(self, now_s: float, dialect: str, vehicle: str, mav_type: int, sysid: int,
                  compid: int) -> Telemetry | None:
        """The link's telemetry at ``now_s`` from what it heard (None before a heartbeat
        and a position)."""
        if self.hb_s is None or self.pos_s is None or self.pos is None or self.vel is None:
            return None
        return Telemetry(
            time_s=self.pos_s, pos_ned_m=self.pos.copy(), vel_ned_m_s=self.vel.copy(),
            armed=self.armed, mode=self.mode, custom_mode=self.custom_mode,
            landed=self.landed, dialect=dialect,  # type: ignore[arg-type]
            vehicle=vehicle,  # type: ignore[arg-type]
            mav_type=mav_type, sysid=sysid, compid=compid,
            heartbeat_age_s=now_s - self.hb_s, position_age_s=now_s - self.pos_s,
            home_alt_amsl_m=self.home_alt_m, autopilot_time_s=self.boot_s,
            yaw_rad=self.yaw_rad, **origin_fields(self.origin))  # type: ignore[arg-type]


class MonotonicClock(Protocol):
    """Any clock with monotonic seconds (the companion's ``Clock`` is one)."""

    def monotonic(self) -> float: ...


@runtime_checkable
class MovableClock(Protocol):
    """A clock that can be moved (the companion's ``ManualClock`` is one)."""

    def monotonic(self) -> float: ...

    def advance(self, dt_s: float) -> None: ...


class OwnClock:
    """The link's own clock when none is injected."""

    def __init__(self, start_s: float) -> None:
        self._t = float(start_s)

    def monotonic(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> None:
        self._t += dt_s
