"""The samples held between two ticks: bounded, fair, and every drop counted.

Zenoh calls :meth:`Inbox.put` for every sample it receives (on its own callback thread);
the loop calls :meth:`Inbox.take` once per tick. Nothing is dropped silently (issue 12
item 7: a ring channel dropped 316k of 434k flood samples and no counter showed it):

- ``received``: every sample ``put``, counted under the lock as it arrives;
- ``superseded``: a sample replaced by a newer one of the same key before a tick took it
  (each key holds at most ``per_key`` samples, the newest; a key publishing one track,
  the usual case, needs only its newest sample, since the filter folds in one measurement
  per track per tick anyway);
- ``overflow``: a sample refused because the inbox already held ``capacity`` samples or
  ``max_bytes`` bytes of payload (memory stays bounded whatever arrives);
- ``taken``: handed to the tick, which decodes and counts each one (accepted, rejected by
  kind, or superseded by a newer sample of the same track in the same tick).

At every moment ``received == taken + superseded + overflow + pending``.

Fairness: :meth:`take` hands out at most ``max_samples`` samples and ``max_bytes`` bytes
per tick (the tick's work is bounded), whole keys in the order they first became pending;
what it leaves stays for the next tick (and is superseded there if newer samples arrive),
so under a flood every key is still served within a few ticks.
"""

from __future__ import annotations

import threading
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass

#: ``(key, payload, recv_wall_s)``: the Zenoh key, the raw bytes, the UNIX time of arrival.
Received = tuple[str, bytes, float]


@dataclass(frozen=True, slots=True)
class InboxCounts:
    """The inbox's counters (see the module docstring)."""

    received: int = 0
    taken: int = 0
    superseded: int = 0
    overflow: int = 0
    pending: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"received": self.received, "taken": self.taken,
                "superseded": self.superseded, "overflow": self.overflow,
                "pending": self.pending}


class Inbox:
    """Samples by key, newest kept, bounded in count and bytes (see the module docstring).

    Parameters
    ----------
    capacity : int
        Most samples held at once (>= 1).
    per_key : int
        Most samples held per key (the newest; >= 1).
    max_bytes : int
        Most payload bytes held at once.
    on_put : callable, optional
        Called after each sample was stored (rings the loop's doorbell); runs on the
        caller's thread, so it must only set a flag.
    """

    def __init__(self, capacity: int, per_key: int, max_bytes: int,
                 on_put: Callable[[], None] | None = None) -> None:
        if capacity < 1 or per_key < 1 or max_bytes < 1:
            raise ValueError(f"capacity, per_key and max_bytes must be >= 1, got "
                             f"{capacity}, {per_key}, {max_bytes}")
        self.capacity = capacity
        self.per_key = per_key
        self.max_bytes = max_bytes
        self._on_put = on_put
        self._lock = threading.Lock()
        self._held: OrderedDict[str, deque[tuple[bytes, float]]] = OrderedDict()
        self._n = 0
        self._bytes = 0
        self._received = self._taken = self._superseded = self._overflow = 0

    def put(self, key: str, payload: bytes, recv_wall_s: float) -> None:
        """Hold one sample (any thread; never blocks beyond the short lock)."""
        size = len(payload)
        with self._lock:
            self._received += 1
            q = self._held.get(key)
            if q is not None and len(q) >= self.per_key:
                old, _ = q.popleft()  # this key's oldest gives way to its newest
                self._superseded += 1
                self._n -= 1
                self._bytes -= len(old)
            while q and (self._n >= self.capacity or self._bytes + size > self.max_bytes):
                old, _ = q.popleft()  # full: the key's own older samples go first
                self._superseded += 1
                self._n -= 1
                self._bytes -= len(old)
            if self._n >= self.capacity or self._bytes + size > self.max_bytes:
                self._overflow += 1
                return
            if q is None:
                q = self._held[key] = deque()
            q.append((payload, recv_wall_s))
            self._n += 1
            self._bytes += size
        if self._on_put is not None:
            self._on_put()

    def take(self, max_samples: int, max_bytes: int) -> list[Received]:
        """At most ``max_samples`` samples and ``max_bytes`` payload bytes (the first
        sample always fits), whole keys in the order they became pending, oldest first
        within a key. A first key holding more than fits gives its newest samples that
        fit (the older ones are counted superseded)."""
        out: list[Received] = []
        used = 0
        with self._lock:
            while self._held:
                key, q = next(iter(self._held.items()))
                size = sum(len(p) for p, _ in q)
                if len(out) + len(q) > max_samples or (out and used + size > max_bytes):
                    if out:
                        break  # the next tick starts with this key
                    while len(q) > 1 and (len(q) > max_samples or size > max_bytes):
                        old, _ = q.popleft()
                        self._superseded += 1
                        self._n -= 1
                        self._bytes -= len(old)
                        size -= len(old)
                del self._held[key]
                for payload, recv_s in q:
                    out.append((key, payload, recv_s))
                used += size
                self._n -= len(q)
                self._bytes -= size
            self._taken += len(out)
        return out

    def counts(self) -> InboxCounts:
        with self._lock:
            return InboxCounts(self._received, self._taken, self._superseded,
                               self._overflow, self._n)
