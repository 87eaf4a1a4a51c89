"""The track-source seam: where a tick's track samples and operator commands come from.

A :class:`TrackSource` hands over, without blocking, everything that arrived since the
last call as one :class:`Drained` record: raw payloads with their key and receive time,
exactly what the tick decodes (so a recorder can store it and a replay feed it back).
Online that is :class:`ZenohTrackSource` (ring channels: Zenoh's threads never wait for
the loop and never run our code); offline, :class:`apf_mav.sim.world_source
.SimulatedWorldSource` builds the same messages from a scenario.

Where the work per tick is bounded (a flood must not starve the loop), this is the place:
a source's ``drain`` takes at most its capacity per key expression and counts what the
ring dropped; coalescing by track id happens in the tick's intake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from apf_mav.companion.clock import Clock
from apf_mav.io import zenoh_io

#: ``(key, payload, recv_wall_s)``: the Zenoh key, the raw bytes, and the UNIX time the
#: sample was taken from the source (an upper bound of its arrival).
Received = tuple[str, bytes, float]


@dataclass(frozen=True, slots=True)
class Drained:
    """What one drain returned: track samples and operator-command samples, oldest first
    per key expression."""

    tracks: tuple[Received, ...] = ()
    commands: tuple[Received, ...] = ()


class TrackSource(Protocol):
    """Track samples and operator commands for one vehicle."""

    def drain(self) -> Drained:
        """Everything received since the last call. Never blocks."""
        ...

    def close(self) -> None: ...


class ZenohTrackSource:
    """Track and command samples from Zenoh subscribers on ring channels.

    Parameters
    ----------
    session : zenoh.Session
        Open; the caller closes it after this source.
    track_keys : sequence of str
        Key expressions of the goal, obstacle and fleet tracks.
    command_key : str
        The vehicle's operator command key.
    capacity : int
        Ring size per track key expression (oldest dropped first when full).
    clock : Clock
        Stamps the receive time (``wall()``) of each drain.
    """

    def __init__(self, session: Any, track_keys: Sequence[str], command_key: str,
                 capacity: int, clock: Clock) -> None:
        self._clock = clock
        self._tracks = zenoh_io.TrackSubscriber(session, list(track_keys), capacity)
        try:
            self._commands = zenoh_io.TrackSubscriber(session, [command_key], 16)
        except BaseException:
            self._tracks.close()
            raise

    def drain(self) -> Drained:
        now = self._clock.wall()
        return Drained(tuple((k, p, now) for k, p, _ in self._tracks.drain()),
                       tuple((k, p, now) for k, p, _ in self._commands.drain()))

    def close(self) -> None:
        self._tracks.close()
        self._commands.close()
