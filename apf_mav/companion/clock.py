"""The companion's clocks, injected: the system's (online) or a manual one (offline).

The tick reads time only through a :class:`Clock`: ``monotonic()`` for its deadlines,
timeouts and ages, ``wall()`` (UNIX epoch seconds) for track stamps. Online that is
:data:`SYSTEM_CLOCK`; offline (:mod:`apf_mav.sim.chain`, replay) a :class:`ManualClock`
that moves only when told to, so the very same tick runs deterministically and as fast
as the CPU allows. One :class:`ClockReading` per tick is part of the tick's recorded
inputs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol


class Clock(Protocol):
    """Monotonic seconds (any origin) and wall-clock seconds (UNIX epoch)."""

    def monotonic(self) -> float: ...

    def wall(self) -> float: ...


@dataclass(frozen=True, slots=True)
class ClockReading:
    """The clock as one tick saw it: ``mono_s`` monotonic s, ``wall_s`` UNIX epoch s."""

    mono_s: float
    wall_s: float


class SystemClock:
    """``time.monotonic`` and ``time.time``."""

    def monotonic(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time()


SYSTEM_CLOCK = SystemClock()


class ManualClock:
    """A clock that moves only by :meth:`advance`; wall = ``wall0_s`` + elapsed.

    Parameters
    ----------
    mono0_s, wall0_s : float
        The readings at creation (defaults: 1000 s monotonic, 2024-01-01 00:00 UTC).
    """

    def __init__(self, mono0_s: float = 1000.0, wall0_s: float = 1_704_067_200.0) -> None:
        self._mono0, self._wall0 = float(mono0_s), float(wall0_s)
        self._elapsed = 0.0

    def monotonic(self) -> float:
        return self._mono0 + self._elapsed

    def wall(self) -> float:
        return self._wall0 + self._elapsed

    @property
    def elapsed_s(self) -> float:
        """Seconds advanced since creation."""
        return self._elapsed

    def advance(self, dt_s: float) -> None:
        """Move both readings forward by ``dt_s`` (>= 0, finite) seconds."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be a finite number >= 0, got {dt_s!r}")
        self._elapsed += dt_s

    def read(self) -> ClockReading:
        return ClockReading(self.monotonic(), self.wall())
