"""The track-source seam: where a tick's track samples and operator commands come from.

A :class:`TrackSource` hands over, without blocking, what arrived since the last call as
one :class:`Drained` record: raw payloads with their key and receive time, exactly what
the tick decodes (so a recorder can store it and a replay feed it back). Online that is
:class:`ZenohTrackSource`; offline, :class:`apf_mav.sim.world_source
.SimulatedWorldSource` builds the same messages from a scenario.

The work per tick is bounded here (a flood must not starve the loop, issue 12 item 7):
Zenoh hands every sample to an :class:`~apf_mav.companion.inbox.Inbox` (a callback that
only counts and stores under a short lock: bounded in samples and bytes, an obstacle
track's newest sample kept per key, before any decoding; every drop counted), and each
:meth:`ZenohTrackSource.drain` takes at most :class:`DrainLimits` ``max_samples`` /
``max_bytes``, the goal's samples first, and fewer while the ticks take more than
``busy_share`` of the period (:meth:`ZenohTrackSource.pace`: the loop keeps its deadlines
on a busy machine; what is left is superseded by newer samples, counted).
Coalescing by track id (only a track's newest sample reaches the filter, a goal's samples
all do) is the tick's intake's (:mod:`apf_mav.companion.intake`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from apf_mav.companion.clock import Clock
from apf_mav.companion.inbox import Inbox, InboxCounts, Received

log = logging.getLogger(__name__)

__all__ = ["DrainLimits", "Drained", "Paced", "Received", "TrackSource", "ZenohTrackSource"]


@dataclass(frozen=True, slots=True)
class Drained:
    """What one drain returned: track samples and operator-command samples, oldest first
    per key; ``inbox``: the source's counters right after this drain (None for a source
    that drops nothing, e.g. the simulated world)."""

    tracks: tuple[Received, ...] = ()
    commands: tuple[Received, ...] = ()
    inbox: InboxCounts | None = None


class TrackSource(Protocol):
    """Track samples and operator commands for one vehicle."""

    def drain(self) -> Drained:
        """What was received since the last call (bounded per call). Never blocks."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class DrainLimits:
    """Bounds of the online source.

    ``capacity`` / ``max_bytes_held``: samples and payload bytes held between two ticks
    for the obstacle and fleet keys (the goal's inbox holds ``goal_capacity``);
    ``per_key``: samples kept per key (one per track id, its newest, for one-track
    messages; a key carrying many ids needs one per id); ``max_samples`` / ``max_bytes``:
    taken per tick, goal first (about 1000 tracks of 250 bytes: a few milliseconds of
    decode), shrunk down to ``min_samples`` / ``min_bytes`` while ticks take more than
    ``busy_share`` of the period.
    """

    capacity: int = 1024
    max_bytes_held: int = 1 << 20
    per_key: int = 256
    goal_capacity: int = 64
    max_samples: int = 1024
    max_bytes: int = 256 << 10
    min_samples: int = 32
    min_bytes: int = 32 << 10
    busy_share: float = 0.4


@runtime_checkable
class Paced(Protocol):
    """A source whose per-tick budget follows how long the ticks take."""

    def pace(self, busy_s: float, period_s: float) -> None:
        """The tick that just ran took ``busy_s`` of a ``period_s`` period."""
        ...


class ZenohTrackSource:
    """Track and command samples from Zenoh subscribers, through counted inboxes.

    Parameters
    ----------
    session : zenoh.Session
        Open; the caller closes it after this source.
    goal_key : str
        This vehicle's goal key (its own inbox, taken first every tick).
    track_keys : sequence of str
        Key expressions of the obstacle and fleet tracks.
    command_key : str
        The vehicle's operator command key.
    limits : DrainLimits
    clock : Clock
        Stamps each sample's receive time (``wall()``) as it arrives.
    on_sample : callable, optional
        Called (on Zenoh's callback thread) after each track sample was stored: the
        loop's doorbell (it must only set a flag).
    """

    def __init__(self, session: Any, goal_key: str, track_keys: Sequence[str],
                 command_key: str, limits: DrainLimits, clock: Clock,
                 on_sample: Callable[[], None] | None = None) -> None:
        self.limits = limits
        self._clock = clock
        self._budget = float(limits.max_samples)
        self._ring: Callable[[], None] | None = None
        self.goal = Inbox(limits.goal_capacity, limits.goal_capacity, limits.max_bytes_held,
                          coalesce=False, on_put=on_sample)
        # an obstacle sample rings only while the source sheds nothing: under a flood the
        # early ticks (a latency gain) go first, the goal's still ring
        self._ring = on_sample
        self.tracks = Inbox(limits.capacity, limits.per_key, limits.max_bytes_held,
                            coalesce=True, on_put=None if on_sample is None else self._ring_track)
        self.commands = Inbox(16, 16, 1 << 16, coalesce=False)
        self._subs: list[Any] = []
        try:
            self._subscribe(session, goal_key, self.goal)
            for key in track_keys:
                self._subscribe(session, key, self.tracks)
            self._subscribe(session, command_key, self.commands)
        except BaseException:
            self.close()
            raise

    def _ring_track(self) -> None:
        if self._ring is not None and self._budget >= self.limits.max_samples:
            self._ring()

    def _subscribe(self, session: Any, keyexpr: str, inbox: Inbox) -> None:
        import zenoh

        wall = self._clock.wall
        put = inbox.put
        put_kind = zenoh.SampleKind.PUT

        def on_sample(sample: Any) -> None:  # Zenoh's thread: count and store, nothing else
            if sample.kind == put_kind:
                put(str(sample.key_expr), sample.payload.to_bytes(), wall())

        try:
            # indirect (the default): Zenoh hands samples to a Python thread of its own
            # through a bounded queue (a slow consumer slows the sender, never grows memory)
            self._subs.append(session.declare_subscriber(keyexpr,
                                                         zenoh.handlers.Callback(on_sample)))
        except zenoh.ZError as exc:
            raise ValueError(f"cannot subscribe to {keyexpr!r}: {exc}") from None

    def drain(self) -> Drained:
        lim = self.limits
        goal = self.goal.take(lim.goal_capacity, lim.max_bytes)
        used = sum(len(p) for _, p, _ in goal)
        share = self._budget / lim.max_samples
        rest = self.tracks.take(max(1, int(self._budget) - len(goal)),
                                max(1, max(lim.min_bytes, int(share * lim.max_bytes)) - used))
        commands = self.commands.take(16, 1 << 16)
        return Drained(tuple(goal + rest), tuple(commands), self.counts())

    def pace(self, busy_s: float, period_s: float) -> None:
        """Adapt the per-tick budget so that ticks stay within ``busy_share`` of the
        period (on a busy machine too): it shrinks by 30 % after a tick over that share,
        grows by 10 % after one under half of it, within ``[min_samples, max_samples]``.
        The budget decides only how many samples a drain takes (what it took is in the
        :class:`Drained` record, so a replay sees exactly the same)."""
        lim, b = self.limits, self._budget
        if busy_s > lim.busy_share * period_s:
            b *= 0.7
        elif busy_s < 0.5 * lim.busy_share * period_s:
            b = b * 1.1 + 1.0
        self._budget = min(float(lim.max_samples), max(float(lim.min_samples), b))

    @property
    def budget(self) -> int:
        """Track samples (goal included) the next drain may take."""
        return int(self._budget)

    def counts(self) -> InboxCounts:
        """The track inboxes' counters, summed, and the command inbox's drops."""
        a, b, c = self.goal.counts(), self.tracks.counts(), self.commands.counts()
        return InboxCounts(a.received + b.received, a.taken + b.taken,
                           a.superseded + b.superseded, a.overflow + b.overflow,
                           a.pending + b.pending, goal_received=a.received,
                           commands_dropped=c.superseded + c.overflow)

    def close(self) -> None:
        """Undeclare the subscribers (idempotent)."""
        for sub in self._subs:
            sub.undeclare()
        self._subs = []
