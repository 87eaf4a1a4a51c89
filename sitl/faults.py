"""Fault injection on the MAVLink link: packet loss, delay (with jitter), duplication.

:class:`FaultInjector` decides, per packet, when (if ever) and how many times it is
delivered; :class:`DelayLine` holds delayed packets until they are due. Both are
deterministic for a seed; neither does I/O.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

from sitl.autopilot_config import LinkFaults

T = TypeVar("T")


@dataclass
class FaultCounters:
    packets: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0


class FaultInjector:
    """Per-packet fault decisions for one direction of the link.

    Parameters
    ----------
    faults
        Probabilities and delays.
    seed
        Seeds the generator: the same seed and packet sequence give the same faults.
    """

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.faults = faults
        self._rng = np.random.default_rng(seed)
        self.counters = FaultCounters()

    @property
    def active(self) -> bool:
        return self.faults.active

    def deliveries(self, now_s: float) -> list[float]:
        """Delivery times (s, same clock as ``now_s``) of one packet sent at ``now_s``:
        empty if lost, two entries if duplicated."""
        f = self.faults
        self.counters.packets += 1
        if not f.active:
            return [now_s]
        if f.loss_probability and self._rng.random() < f.loss_probability:
            self.counters.dropped += 1
            return []
        copies = 1
        if f.duplicate_probability and self._rng.random() < f.duplicate_probability:
            self.counters.duplicated += 1
            copies = 2
        times = []
        for _ in range(copies):
            delay_ms = f.delay_ms
            if f.jitter_ms:
                delay_ms += float(self._rng.uniform(0.0, f.jitter_ms))
            times.append(now_s + delay_ms / 1000.0)
        if f.delay_ms or f.jitter_ms:
            self.counters.delayed += 1
        return times


@dataclass(order=True)
class _Item(Generic[T]):
    due_s: float
    order: int
    payload: T = field(compare=False)


class DelayLine(Generic[T]):
    """Thread-safe time-ordered queue: ``push(due_s, item)``, ``pop_due(now_s)``."""

    def __init__(self) -> None:
        self._heap: list[_Item[T]] = []
        self._counter = itertools.count()
        self._lock = threading.Lock()

    def push(self, due_s: float, item: T) -> None:
        with self._lock:
            heapq.heappush(self._heap, _Item(due_s, next(self._counter), item))

    def pop_due(self, now_s: float) -> list[T]:
        out: list[T] = []
        with self._lock:
            while self._heap and self._heap[0].due_s <= now_s:
                out.append(heapq.heappop(self._heap).payload)
        return out

    def next_due_s(self) -> float | None:
        with self._lock:
            return self._heap[0].due_s if self._heap else None

    def __len__(self) -> int:
        with self._lock:
            return len(self._heap)
