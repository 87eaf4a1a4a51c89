"""The ROS 2 bridge in the companion's parts: its tracks join the track source, its
publishers the status and setpoint outputs (:mod:`apf_mav.io.ros2`)."""

from __future__ import annotations

from collections.abc import Sequence

from apf_mav.companion.clock import Clock
from apf_mav.companion.reporter import Publish
from apf_mav.companion.sources import Drained, Paced, TrackSource
from apf_mav.io.ros2 import RosTrackInput


class RosTrackSource:
    """The ROS 2 topics' tracks (already v1 JSON) as a :class:`TrackSource`; no commands."""

    def __init__(self, ros_input: RosTrackInput, clock: Clock) -> None:
        self._input = ros_input
        self._clock = clock

    def drain(self) -> Drained:
        return Drained(tuple(self._input.drain(self._clock.wall())))

    def close(self) -> None:
        self._input.close()


class MergedSource:
    """Several track sources as one: their drains concatenated, in order."""

    def __init__(self, sources: Sequence[TrackSource]) -> None:
        self._sources = tuple(sources)

    def drain(self) -> Drained:
        parts = [s.drain() for s in self._sources]
        counted = [p.inbox for p in parts if p.inbox is not None]
        return Drained(tuple(r for p in parts for r in p.tracks),
                       tuple(r for p in parts for r in p.commands),
                       counted[0] if len(counted) == 1 else None)

    def pace(self, busy_s: float, period_s: float) -> None:
        """Hand the tick's cost to the sources that pace their drain."""
        for s in self._sources:
            if isinstance(s, Paced):
                s.pace(busy_s, period_s)

    def close(self) -> None:
        for s in self._sources:
            s.close()


class Tee:
    """A :class:`Publish` sink that puts each payload on every sink it was given."""

    def __init__(self, *sinks: Publish) -> None:
        self._sinks = sinks

    def put(self, payload: bytes) -> None:
        for sink in self._sinks:
            sink.put(payload)
