"""Early ticks (issue 13 item 4) and the inbox that feeds them (issue 12 item 7), pure.

The scheduler runs on a fake clock whose doorbell delivers rings at given times; every
expected tick time is derived by hand from the rules of ``EarlyTicks``: a ring gets a tick
at once, or once ``min_spacing_s`` after the previous tick, or once the token bucket has a
token, unless that lands within ``min_spacing_s`` of the next deadline, which then serves
it; the deadline grid never moves.
"""

from __future__ import annotations

import bisect
import threading

import numpy as np
import pytest

from apf_mav.companion.inbox import Inbox
from apf_mav.companion.loop import DeadlineScheduler, Doorbell, EarlyTicks, TickInfo

pytestmark = pytest.mark.unit

PERIOD = 0.02  # 50 Hz


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class ScriptedBell(Doorbell):
    """A doorbell whose samples ring at scripted times of a fake clock; ``wait`` moves
    the clock (to the timeout, or to the first ring it listens for)."""

    def __init__(self, clock: FakeClock, rings: list[float], stop_at: float | None = None):
        super().__init__()
        self.clock = clock
        self.rings = sorted(rings)
        self.stop_at = stop_at
        self.stopped = False  # the scheduler took the stop request
        self._seen = 0

    def _deliver(self, until: float) -> None:
        k = bisect.bisect_right(self.rings, until)
        if k > self._seen:
            self._seen = k
            self._sample = True
        if self.stop_at is not None and self.stop_at <= until:
            self._urgent = True

    def take_sample(self) -> bool:
        self._deliver(self.clock.t)
        return super().take_sample()

    @property
    def urgent(self) -> bool:
        self._deliver(self.clock.t)
        return self._urgent

    def take_urgent(self) -> bool:
        self._deliver(self.clock.t)
        rang = super().take_urgent()
        if rang:
            self.stop_at = None  # one stop request, rung once
            self.stopped = True
        return rang

    def wait(self, timeout_s: float, samples: bool) -> None:
        end = self.clock.t + max(0.0, timeout_s)
        events = []
        if samples and self._seen < len(self.rings) and self.rings[self._seen] <= end:
            events.append(self.rings[self._seen])
        if self.stop_at is not None and self.clock.t < self.stop_at <= end:
            events.append(self.stop_at)
        self.clock.t = max(self.clock.t, min(events)) if events else end
        self._deliver(self.clock.t)


def run(rings: list[float], until: float, early: EarlyTicks | None,
        stop_at: float | None = None, after_stop: int = 0) -> list[TickInfo]:
    """The ticks until ``until``; with ``stop_at``, until the stop request's tick and then
    ``after_stop`` more."""
    clock = FakeClock()
    bell = ScriptedBell(clock, rings, stop_at)
    s = DeadlineScheduler(1.0 / PERIOD, clock=clock, bell=bell, early=early)
    out = []
    left = None
    while True:
        info = s.wait()
        if info.started_s >= until:
            return out
        out.append(info)
        if left is not None:
            left -= 1
        elif stop_at is not None and bell.stopped:
            left = after_stop
        if left == 0:
            return out


def starts(ticks: list[TickInfo], early: bool | None = None) -> list[float]:
    return [round(t.started_s, 9) for t in ticks if early is None or t.early == early]


EARLY = EarlyTicks(min_spacing_s=0.003, extra_hz=50.0, burst=2.0)


def test_a_sample_between_deadlines_gets_a_tick_at_once() -> None:
    ticks = run([0.005, 0.047], 0.1, EARLY)
    assert starts(ticks, early=True) == [0.005, 0.047]
    # the grid is untouched: 0, 20, 40, 60, 80 ms
    assert starts(ticks, early=False) == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])
    assert [t.index for t in ticks] == list(range(len(ticks)))


def test_spacing_from_the_previous_tick_and_from_the_next_deadline() -> None:
    # 1 ms after the 20 ms tick: waits until 23 ms; 18.5 ms: within 3 ms of the 40 ms
    # deadline, which serves it (no early tick)
    ticks = run([0.021, 0.0385], 0.06, EARLY)
    assert starts(ticks, early=True) == [0.023]
    assert starts(ticks, early=False) == pytest.approx([0.0, 0.02, 0.04])


def test_without_early_ticks_samples_wait_for_the_deadline() -> None:
    ticks = run([0.005, 0.047], 0.1, None)
    assert all(not t.early for t in ticks)
    assert starts(ticks) == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])


def test_a_flood_is_held_to_the_extra_rate_and_the_spacing() -> None:
    rings = [float(x) for x in np.arange(0.0001, 2.0, 0.0001)]  # 10 kHz for 2 s
    ticks = run(rings, 2.0, EARLY)
    t = np.array(starts(ticks))
    assert np.all(np.diff(t) >= EARLY.min_spacing_s - 1e-9)
    grid = starts(ticks, early=False)
    assert grid == pytest.approx([PERIOD * k for k in range(len(grid))])
    # in any window of w seconds at most 50 w (the bucket's rate) + 2 (its burst) + 1
    # early ticks; over the 2 s: 100 + 3
    n_early = len(starts(ticks, early=True))
    assert 90 <= n_early <= 103
    for w in (0.1, 0.5, 1.0):
        e = np.array(starts(ticks, early=True))
        most = max(np.count_nonzero((e >= a) & (e < a + w)) for a in e)
        assert most <= 50 * w + 3


def test_a_stop_request_ticks_at_once() -> None:
    ticks = run([], 1.0, EARLY, stop_at=0.031)
    assert starts(ticks)[:2] == pytest.approx([0.0, 0.02])
    assert starts(ticks)[-1] == pytest.approx(0.031)


def test_after_a_stop_request_the_deadlines_hold() -> None:
    """The stop request's tick runs at once, once; the ticks after it (the brake, the
    handover) keep the grid, they do not run back to back."""
    ticks = run([], 1.0, EARLY, stop_at=0.031, after_stop=4)
    assert starts(ticks) == pytest.approx([0.0, 0.02, 0.031, 0.06, 0.08, 0.10, 0.12])


# ---------------------------------------------------------------------- the inbox
def test_inbox_keeps_the_newest_per_key_and_counts_the_rest() -> None:
    box = Inbox(capacity=100, per_key=2, max_bytes=10_000, coalesce=False)
    for k in range(5):
        box.put("a", b"a%d" % k, float(k))
    box.put("b", b"b0", 9.0)
    got = box.take(100, 10_000)
    assert got == [("a", b"a3", 3.0), ("a", b"a4", 4.0), ("b", b"b0", 9.0)]
    c = box.counts()
    assert (c.received, c.taken, c.superseded, c.overflow, c.pending) == (6, 3, 3, 0, 0)


def test_inbox_bounds_count_and_bytes() -> None:
    box = Inbox(capacity=3, per_key=8, max_bytes=10, coalesce=False)
    for key in "abcd":
        box.put(key, b"xx", 0.0)  # the fourth key finds the inbox full
    box.put("a", b"yy", 1.0)  # a key already held gives way to its own newest
    box.put("e", b"z" * 11, 0.0)  # larger than the inbox
    c = box.counts()
    assert (c.received, c.superseded, c.overflow, c.pending) == (6, 1, 2, 3)
    assert [(k, p) for k, p, _ in box.take(10, 100)] == [("a", b"yy"), ("b", b"xx"),
                                                        ("c", b"xx")]


def test_inbox_take_is_budgeted_and_fair() -> None:
    box = Inbox(capacity=100, per_key=4, max_bytes=10_000, coalesce=False)
    for key in "abc":
        for k in range(3):
            box.put(key, b"%s%d" % (key.encode(), k), 0.0)
    first = box.take(5, 10_000)  # whole keys: a (3) fits, b (3) would not
    assert [p for _, p, _ in first] == [b"a0", b"a1", b"a2"]
    box.put("a", b"a9", 1.0)  # a comes back behind b and c
    assert [k for k, _, _ in box.take(6, 10_000)] == ["b"] * 3 + ["c"] * 3
    assert [p for _, p, _ in box.take(6, 10_000)] == [b"a9"]
    # a first key larger than the budget gives its newest samples that fit
    for k in range(4):
        box.put("d", b"d%d" % k, 0.0)
    assert [p for _, p, _ in box.take(2, 10_000)] == [b"d2", b"d3"]
    c = box.counts()
    assert c.received == c.taken + c.superseded + c.overflow + c.pending
    assert (c.superseded, c.pending) == (2, 0)


def test_inbox_coalesces_one_track_messages_by_id_before_decoding() -> None:
    box = Inbox(capacity=100, per_key=8, max_bytes=10_000, coalesce=True)
    msgs = [("k", b'{"id":"a","n":1}'), ("k", b'{"id":"b","n":1}'), ("k", b'{"id":"a","n":2}'),
            ("j", b'{"id":"a","n":3}'),  # another key: another source, kept
            ("k", b'{"tracks":[{"id":"a"},{"id":"b"}]}'),  # a batch of a and b: its own key
            ("k", b'{"id":"a","s":"\\u0041"}'),  # escapes: held as itself
            ("k", b'{"id" : "b", "n": 2}'),  # JSON whitespace: the same track b
            ("k", b'{"id":"a","x":{"id":"b"}}')]  # names a, b as the batch did: replaces it
    for key, payload in msgs:
        box.put(key, payload, 0.0)
    got = [(k, p) for k, p, _ in box.take(100, 10_000)]
    assert got == [("k", b'{"id":"a","n":2}'), msgs[5], ("k", b'{"id" : "b", "n": 2}'),
                   msgs[7], ("j", b'{"id":"a","n":3}')]
    c = box.counts()
    assert (c.received, c.superseded, c.taken) == (8, 3, 5)


def test_inbox_counts_add_up_under_concurrent_puts() -> None:
    box = Inbox(capacity=64, per_key=4, max_bytes=1 << 20, coalesce=True)
    n_threads, per_thread = 4, 5000

    def flood(t: int) -> None:
        for k in range(per_thread):
            box.put(f"t{t}/{k % 50}", b'{"id":"%d"}' % (k % 7), 0.0)

    threads = [threading.Thread(target=flood, args=(t,)) for t in range(n_threads)]
    for th in threads:
        th.start()
    taken = 0
    while any(th.is_alive() for th in threads):
        taken += len(box.take(16, 1 << 20))
    for th in threads:
        th.join()
    taken += len(box.take(10_000, 1 << 30))
    c = box.counts()
    assert c.received == n_threads * per_thread
    assert c.pending == 0 and c.taken == taken
    assert c.received == c.taken + c.superseded + c.overflow
