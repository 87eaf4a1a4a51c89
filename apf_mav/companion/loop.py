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
never waits (offline, faster than real time). Online, a new sample may start a tick
between two deadlines (:class:`EarlyTicks`: a minimum spacing, an average bound on the
extra ticks, the deadline grid unchanged), so a goal or obstacle that changes the plan
reaches the vehicle without waiting for the next deadline.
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
    scheduler's totals so far (overruns, skipped deadlines). ``early``: a tick between two
    deadlines, woken by a new sample (its deadline is its start)."""

    index: int
    deadline_s: float
    started_s: float
    skipped: int
    overruns_total: int = 0
    skipped_total: int = 0
    early: bool = False


class Scheduler(Protocol):
    """Hands out ticks: :meth:`wait` returns when the next one is due."""

    period_s: float

    def wait(self) -> TickInfo: ...


class Doorbell:
    """Rung by new samples (any thread: Zenoh's callback) and by a stop request; the
    scheduler waits on it. A ring while one is pending costs a flag check."""

    def __init__(self) -> None:
        # re-entrant: a signal handler (a stop request) may ring while this thread holds it
        self._cond = threading.Condition(threading.RLock())
        self._sample = False
        self._urgent = False

    def ring(self) -> None:
        """A new sample arrived."""
        if self._sample:  # already rung and not yet seen: nothing to do
            return
        with self._cond:
            self._sample = True
            self._cond.notify()

    def ring_urgent(self) -> None:
        """A stop request: the scheduler runs a tick at once."""
        with self._cond:
            self._urgent = True
            self._cond.notify()

    @property
    def urgent(self) -> bool:
        return self._urgent

    def take_urgent(self) -> bool:
        """Whether a stop request rang since the last call (and forget it): the scheduler
        runs one tick at once for it, then keeps its deadlines (a flag left set made every
        wait return at once: the loop spun through BRAKE and HANDOVER at ~1 kHz)."""
        with self._cond:
            rang, self._urgent = self._urgent, False
            return rang

    def take_sample(self) -> bool:
        """Whether a sample rang since the last call (and forget it)."""
        with self._cond:
            rang, self._sample = self._sample, False
            return rang

    def wait(self, timeout_s: float, samples: bool) -> None:
        """Until ``timeout_s`` passes, a stop request, or (with ``samples``) a sample."""
        with self._cond:
            self._cond.wait_for(lambda: self._urgent or (samples and self._sample),
                                max(0.0, timeout_s))


@dataclass(frozen=True, slots=True)
class EarlyTicks:
    """When a new sample may start a tick before the next deadline (issue 13 item 4).

    A sample that rings the doorbell gets a tick at once, unless that would come within
    ``min_spacing_s`` of the previous tick (it then waits out the spacing), or the extra
    ticks would exceed ``extra_hz`` on average (a token bucket of ``burst`` ticks: it
    waits for the next token), or either wait would end within ``min_spacing_s`` (or 1.5
    times what the recent ticks took) of the next deadline (the deadline's tick serves
    it, on time). The deadline grid itself never moves,
    so the regular ticks keep their rate and their timing; the vehicle sees at most
    ``rate_hz + extra_hz`` setpoints a second on average (plus the burst), never two
    closer than ``min_spacing_s``.
    """

    min_spacing_s: float
    extra_hz: float
    burst: float = 2.0

    def __post_init__(self) -> None:
        if not (self.min_spacing_s > 0 and self.extra_hz >= 0 and self.burst >= 1):
            raise ValueError(f"EarlyTicks needs min_spacing_s > 0, extra_hz >= 0 and "
                             f"burst >= 1, got {self}")


class DeadlineScheduler:
    """Ticks at ``rate_hz`` on absolute deadlines, and early on a new sample.

    Parameters
    ----------
    rate_hz : float
        Ticks per second (> 0).
    clock : callable
        Monotonic seconds; ``time.monotonic`` by default.
    wake : threading.Event, optional
        Setting it cuts a wait short (a stop request); the tick then runs at once.
    bell : Doorbell, optional
        Instead of ``wake``: stop requests (``ring_urgent``) and new samples (``ring``),
        the latter served by the ``early`` rules.
    early : EarlyTicks, optional
        Ticks between the deadlines for new samples (None: deadlines only).
    """

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic,
                 wake: threading.Event | None = None, *, bell: Doorbell | None = None,
                 early: EarlyTicks | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._wake = wake or threading.Event()
        self._bell = bell
        self._early = early
        self._started = False
        self._next_s = 0.0
        self._last_s = -math.inf
        self._busy_s = 0.0
        self._tokens = early.burst if early is not None else 0.0
        self._tokens_at = -math.inf
        self.index = 0
        self.overruns = 0
        self.skipped = 0
        self.early_ticks = 0

    def wait(self) -> TickInfo:
        """Block until the next deadline or an early tick (the first call returns at
        once)."""
        now = self._clock()
        if not self._started:
            self._started, self._next_s = True, now
        # how long the ticks take (a decaying maximum): an early tick must leave room for
        # itself before the next deadline, or it would make that deadline's tick late
        self._busy_s = max(now - self._last_s, 0.9 * self._busy_s) if self._last_s > -math.inf \
            else 0.0
        skipped = 0
        if now > self._next_s:  # the previous tick ran past this tick's deadline: overrun
            # run this tick at once (late), on the latest deadline already passed; the
            # deadlines before it are skipped, never burst through
            skipped = int((now - self._next_s) // self.period_s)
            self._next_s += skipped * self.period_s
            self.overruns += 1
            self.skipped += skipped
        elif self._bell is not None:
            early = self._wait_bell()
            if early is not None:
                return early
        else:
            delay = self._next_s - now
            if delay > 0 and not self._wake.is_set():
                self._wake.wait(delay)
        start = self._clock()
        info = TickInfo(self.index, self._next_s, start, skipped, self.overruns,
                        self.skipped)
        self.index += 1
        self._next_s += self.period_s
        self._last_s = start
        return info

    def _wait_bell(self) -> TickInfo | None:
        """Wait on the doorbell for the next deadline (None: run it) or an early tick."""
        bell = self._bell
        if bell is None:
            return None
        listen = True  # False once a sample is being served (or left to the deadline)
        until = self._next_s
        while True:
            now = self._clock()
            if now >= self._next_s or bell.take_urgent():
                return None
            if bell.take_sample() and listen and self._early is not None:
                at = self._early_at(now, self._early)
                if at is None:
                    listen, until = False, self._next_s  # the deadline serves it
                else:
                    listen, until = False, at
            if not listen and until <= now:
                return self._early_tick(now)
            bell.wait(until - now, samples=listen)

    def _early_at(self, now: float, e: EarlyTicks) -> float | None:
        """When an early tick may run for a sample seen at ``now`` (None: not before the
        deadline's tick)."""
        at = max(now, self._last_s + e.min_spacing_s)
        tokens = self._refilled(at, e)
        if tokens < 1.0:
            if e.extra_hz <= 0.0:
                return None
            at += (1.0 - tokens) / e.extra_hz
        if self._next_s - at < max(e.min_spacing_s, 1.5 * self._busy_s):
            return None
        return at

    def _refilled(self, t: float, e: EarlyTicks) -> float:
        if self._tokens_at == -math.inf:
            return self._tokens
        return min(e.burst, self._tokens + (t - self._tokens_at) * e.extra_hz)

    def _early_tick(self, now: float) -> TickInfo:
        if self._early is not None:
            self._tokens = self._refilled(now, self._early) - 1.0
        self._tokens_at = now
        self.early_ticks += 1
        info = TickInfo(self.index, now, now, 0, self.overruns, self.skipped, early=True)
        self.index += 1
        self._last_s = now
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
