"""The samples held between two ticks: bounded, coalesced, fair, and every drop counted.

Zenoh calls :meth:`Inbox.put` for every sample it receives (on its own callback thread);
the loop calls :meth:`Inbox.take` once per tick. Nothing is dropped silently (issue 12
item 7: a ring channel dropped 316k of 434k flood samples and no counter showed it):

- ``received``: every sample ``put``, counted under the lock as it arrives;
- ``superseded``: a sample replaced before a tick took it: by a newer sample of the same
  track on the same key (with ``coalesce``: only a track's newest sample matters, the
  filter folds in one measurement per track and tick), or as the oldest of a key holding
  ``per_key`` samples already;
- ``overflow``: a sample refused because the inbox already held ``capacity`` samples or
  ``max_bytes`` bytes of payload (memory stays bounded whatever arrives);
- ``taken``: handed to the tick, which decodes and counts each one (accepted, rejected by
  kind, or coalesced into a newer sample of the same track in the same tick).

At every moment ``received == taken + superseded + overflow + pending``.

Coalescing before decoding (:func:`peek_track_ids`): in a payload without a backslash
every key ``"id"`` with a string value is a track's id (a valid message has its ids
there and nowhere else: without escapes no string can contain that text), so a sample of
a key naming the same ids, in the same order, as one held before it carries newer
samples of the same tracks (one track, or a batch of the same tracks) and replaces it;
any other payload (escapes, no id) is held as its own sample. Samples compete only
within their key (one source), so a source can only ever supersede its own samples.

Fairness: :meth:`take` hands out at most ``max_samples`` samples and ``max_bytes`` bytes
per tick (the tick's work is bounded), whole keys in the order they first became pending;
what it leaves stays for the next tick (and is superseded there if newer samples arrive),
so under a flood every key is still served within a few ticks.
"""

from __future__ import annotations

import itertools
import re
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

#: ``(key, payload, recv_wall_s)``: the Zenoh key, the raw bytes, the UNIX time of arrival.
Received = tuple[str, bytes, float]

#: the key "id" and its string value (JSON whitespace allowed around the colon)
_ID = re.compile(rb'"id"[ \t\r\n]*:[ \t\r\n]*"([^"]*)"')


def peek_track_ids(payload: bytes) -> bytes | None:
    """The track ids a message names, in order, joined by NUL (see the module
    docstring), or None (escapes, or no id)."""
    if b"\\" in payload:
        return None
    found = _ID.findall(payload)
    if not found:
        return None
    return found[0] if len(found) == 1 else b"\0".join(found)


@dataclass(frozen=True, slots=True)
class InboxCounts:
    """The inbox's counters (see the module docstring); ``goal_received``: of
    ``received``, the samples on the vehicle's goal key (a source with a goal inbox);
    ``commands_dropped``: operator-command samples superseded or refused (not track
    samples: outside the identity)."""

    received: int = 0
    taken: int = 0
    superseded: int = 0
    overflow: int = 0
    pending: int = 0
    goal_received: int = 0
    commands_dropped: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"received": self.received, "taken": self.taken,
                "superseded": self.superseded, "overflow": self.overflow,
                "pending": self.pending, "goal_received": self.goal_received,
                "commands_dropped": self.commands_dropped}


class Inbox:
    """Samples by key and track, bounded in count and bytes (see the module docstring).

    Parameters
    ----------
    capacity : int
        Most samples held at once (>= 1).
    per_key : int
        Most samples held per key (the newest; >= 1).
    max_bytes : int
        Most payload bytes held at once.
    coalesce : bool
        Keep only the newest sample of a track per key (obstacles); False keeps every
        sample (a goal's samples are each information for its filter).
    on_put : callable, optional
        Called after each sample was stored (rings the loop's doorbell); runs on the
        caller's thread, so it must only set a flag.
    """

    def __init__(self, capacity: int, per_key: int, max_bytes: int, *, coalesce: bool,
                 on_put: Callable[[], None] | None = None) -> None:
        if capacity < 1 or per_key < 1 or max_bytes < 1:
            raise ValueError(f"capacity, per_key and max_bytes must be >= 1, got "
                             f"{capacity}, {per_key}, {max_bytes}")
        self.capacity = capacity
        self.per_key = per_key
        self.max_bytes = max_bytes
        self.coalesce = coalesce
        self._on_put = on_put
        self._lock = threading.Lock()
        # key -> {track id (bytes) or a unique int: (payload, recv_wall_s)}, both in order
        self._held: OrderedDict[str, dict[bytes | int, tuple[bytes, float]]] = OrderedDict()
        self._unique = itertools.count()
        self._n = 0
        self._bytes = 0
        self._received = self._taken = self._superseded = self._overflow = 0

    def put(self, key: str, payload: bytes, recv_wall_s: float) -> None:
        """Hold one sample (any thread; never blocks beyond the short lock)."""
        size = len(payload)
        track = peek_track_ids(payload) if self.coalesce else None
        with self._lock:
            self._received += 1
            slots = self._held.get(key)
            if slots is not None and track is not None and track in slots:
                old, _ = slots[track]  # the same track's older sample: replaced in place
                self._superseded += 1
                self._n -= 1
                self._bytes -= len(old)
                del slots[track]
            while slots and (len(slots) >= self.per_key or self._n >= self.capacity
                             or self._bytes + size > self.max_bytes):
                self._drop_oldest(slots)  # full: the key's own older samples go first
            if self._n >= self.capacity or self._bytes + size > self.max_bytes:
                self._overflow += 1
                return
            if slots is None:
                slots = self._held[key] = {}
            slots[track if track is not None else next(self._unique)] = (payload, recv_wall_s)
            self._n += 1
            self._bytes += size
        if self._on_put is not None:
            self._on_put()

    def _drop_oldest(self, slots: dict[bytes | int, tuple[bytes, float]]) -> None:
        first = next(iter(slots))
        old, _ = slots.pop(first)
        self._superseded += 1
        self._n -= 1
        self._bytes -= len(old)

    def take(self, max_samples: int, max_bytes: int) -> list[Received]:
        """At most ``max_samples`` samples and ``max_bytes`` payload bytes (the first
        sample always fits), whole keys in the order they became pending, oldest first
        within a key. A first key holding more than fits gives its newest samples that
        fit (the older ones are counted superseded)."""
        out: list[Received] = []
        used = 0
        with self._lock:
            while self._held:
                key, slots = next(iter(self._held.items()))
                size = sum(len(p) for p, _ in slots.values())
                if len(out) + len(slots) > max_samples or (out and used + size > max_bytes):
                    if out:
                        break  # the next tick starts with this key
                    while len(slots) > 1 and (len(slots) > max_samples or size > max_bytes):
                        size -= len(slots[next(iter(slots))][0])
                        self._drop_oldest(slots)
                del self._held[key]
                for payload, recv_s in slots.values():
                    out.append((key, payload, recv_s))
                used += size
                self._n -= len(slots)
                self._bytes -= size
            self._taken += len(out)
        return out

    def counts(self) -> InboxCounts:
        with self._lock:
            return InboxCounts(self._received, self._taken, self._superseded,
                               self._overflow, self._n)
