"""The simulated link's messages and the link side's memory (``sitl/simlink.py``)."""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass

from apf_mav.io.mavlink_link import CommandResult
from sitl.dynamics import Vec
from sitl.telemetry import Snapshot


@dataclass(frozen=True, slots=True)
class Setpoint:
    mask: int
    vel: Vec
    acc: Vec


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


@dataclass(slots=True)
class Heard:
    """What the link side has heard (as a backend's LinkState)."""

    hb_s: float | None = None
    custom_mode: int = 0
    mode: str = ""
    armed: bool = False
    autopilot: int = 0
    pos_s: float | None = None
    pos: Vec | None = None
    vel: Vec | None = None
    landed: bool | None = None
    home_alt_m: float | None = None
