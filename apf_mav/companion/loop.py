"""Fixed-rate, deadline-scheduled ticking and the loop-rate meter.

The loop does not ``sleep(period)`` after each tick (that drifts by the tick's own run
time). It keeps an absolute deadline on the monotonic clock and advances it by exactly
one period per tick: ``next_deadline += period``. A tick that ends past its deadline is an
*overrun*: it is counted, the next tick runs at once (late) and the deadlines missed
before it are skipped (the loop never bursts to catch up, which would send several
setpoints back to back); the tick after it is on the grid again.

Two schedulers share the :class:`Scheduler` shape: :class:`DeadlineScheduler` waits on the
real clock (online); :class:`SteppedScheduler` advances a
:class:`~apf_mav.companion.clock.ManualClock` by exactly the time to the next deadline and
never waits (offline, faster than real time). A scheduler that wakes early on a new sample
(with a minimum spacing) fits the same shape.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from apf_mav.companion.clock import ManualClock


@dataclass(frozen=True, slots=True)
class TickInfo:
    """One tick: its index, its scheduled deadline and the time it actually started
    (monotonic seconds), how many deadlines were skipped just before it, and the
    scheduler's totals so far (overruns, skipped deadlines)."""

    index: int
    deadline_s: float
    started_s: float
    skipped: int
    overruns_total: int = 0
    skipped_total: int = 0


class Scheduler(Protocol):
    """Hands out ticks: :meth:`wait` returns when the next one is due."""

    period_s: float

    def wait(self) -> TickInfo: ...


class DeadlineScheduler:
    """Ticks at ``rate_hz`` on absolute deadlines.

    Parameters
    ----------
    rate_hz : float
        Ticks per second (> 0).
    clock : callable
        Monotonic seconds; ``time.monotonic`` by default.
    wake : threading.Event, optional
        Setting it cuts a wait short (a stop request); the tick then runs at once.
    """

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic,
                 wake: threading.Event | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._wake = wake or threading.Event()
        self._next_s: float | None = None
        self.index = 0
        self.overruns = 0
        self.skipped = 0

    def wait(self) -> TickInfo:
        """Block until the next deadline (the first call returns at once)."""
        now = self._clock()
        if self._next_s is None:
            self._next_s = now
        skipped = 0
        if now > self._next_s:  # the previous tick ran past this tick's deadline: overrun
            # run this tick at once (late), on the latest deadline already passed; the
            # deadlines before it are skipped, never burst through
            skipped = int((now - self._next_s) // self.period_s)
            self._next_s += skipped * self.period_s
            self.overruns += 1
            self.skipped += skipped
        delay = self._next_s - now
        if delay > 0 and not self._wake.is_set():
            self._wake.wait(delay)
        info = TickInfo(self.index, self._next_s, self._clock(), skipped, self.overruns,
                        self.skipped)
        self.index += 1
        self._next_s += self.period_s
        return info


class SteppedScheduler:
    """Ticks at ``rate_hz`` on a :class:`ManualClock`: :meth:`wait` advances the clock to
    the next deadline (the tick itself takes no simulated time) and calls
    ``on_advance(dt_s)`` so the simulated world and vehicle move with it. Never blocks."""

    def __init__(self, rate_hz: float, clock: ManualClock,
                 on_advance: Callable[[float], None] | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._on_advance = on_advance
        self._start = clock.monotonic()
        self.index = 0
        self.overruns = 0
        self.skipped = 0

    def wait(self) -> TickInfo:
        if self.index > 0:
            # the k-th deadline is computed from the start, never accumulated (no drift)
            dt = self._start + self.index * self.period_s - self._clock.monotonic()
            self._clock.advance(max(0.0, dt))
            if self._on_advance is not None:
                self._on_advance(max(0.0, dt))
        else:
            self._start = self._clock.monotonic()  # the first tick runs at once
        now = self._clock.monotonic()
        info = TickInfo(self.index, now, now, 0, 0, 0)
        self.index += 1
        return info


class RateMeter:
    """The measured tick rate over a sliding window (Hz)."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._stamps: collections.deque[float] = collections.deque()

    def tick(self, now_s: float) -> None:
        self._stamps.append(now_s)
        while self._stamps and now_s - self._stamps[0] > self.window_s:
            self._stamps.popleft()

    def rate_hz(self) -> float:
        if len(self._stamps) < 2:
            return 0.0
        span = self._stamps[-1] - self._stamps[0]
        return (len(self._stamps) - 1) / span if span > 0 else 0.0


class Every:
    """True about every ``period_s`` (for 1 Hz heartbeats and status inside the loop)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: float | None = None

    def due(self, now_s: float) -> bool:
        if self._last is None or now_s - self._last >= self.period_s:
            # keep the phase: advance by whole periods, never drift with the tick jitter
            if self._last is None or now_s - self._last > 2 * self.period_s:
                self._last = now_s
            else:
                self._last += self.period_s
            return True
        return False
