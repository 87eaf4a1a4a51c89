"""The mock autopilot's telemetry streams: which message is due when (pure, clock given).

Rates start from ``AutopilotConfig.initial_stream_rates_hz()`` and change at run time with
MAV_CMD_SET_MESSAGE_INTERVAL (interval in us; -1 off; 0 the default), never faster than
the physics rate. Shared by the UDP mock and the simulated link.
"""

from __future__ import annotations

import math

from sitl.rules import ACCEPTED, DENIED
from sitl.telemetry import STREAM_NAMES


class StreamSchedule:
    """Per stream name: its interval (None = off) and when it is next due."""

    def __init__(self, rates_hz: dict[str, float], max_rate_hz: float) -> None:
        self._defaults = dict(rates_hz)
        self._max_rate_hz = max_rate_hz
        self.intervals_s: dict[str, float | None] = {
            name: (1.0 / hz if hz > 0 else None) for name, hz in rates_hz.items()}
        self._next_due_s = dict.fromkeys(self.intervals_s, 0.0)

    def due(self, now_s: float) -> list[str]:
        """The streams due at ``now_s`` (each then scheduled one interval on)."""
        out = []
        for name, interval in self.intervals_s.items():
            if interval is None or now_s < self._next_due_s[name]:
                continue
            nxt = self._next_due_s[name] + interval
            self._next_due_s[name] = nxt if nxt > now_s else now_s + interval
            out.append(name)
        return out

    def set_interval(self, msg_id: int, interval_us: float, now_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL; returns a MAV_RESULT."""
        name = STREAM_NAMES.get(msg_id)
        if name is None or not math.isfinite(interval_us):
            return DENIED
        if interval_us < 0:
            self.intervals_s[name] = None
        elif interval_us == 0:
            hz = self._defaults[name]
            self.intervals_s[name] = 1.0 / hz if hz > 0 else None
        else:
            self.intervals_s[name] = max(interval_us / 1e6, 1.0 / self._max_rate_hz)
        self._next_due_s[name] = now_s
        return ACCEPTED
