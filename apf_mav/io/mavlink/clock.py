"""The autopilot's clock (``time_boot_ms``) mapped to local ``time.monotonic()``.

Why: a sample's age measured from its *receipt* hides every buffer it sat in. After the
companion was stopped for 0.8 s (SIGSTOP, a swap storm), the socket still holds 0.8 s of
telemetry; read back to back, each sample would look new. Aged on the autopilot's own
clock, the backlog is seen as what it is.

How: the offset ``d = t_recv - t_boot`` of each sample is its transport delay plus the
(unknown, constant) difference of the two clocks. Its minimum over recent samples is the
best estimate of the clock difference (the NTP "minimum delay" filter): a sample can
arrive late, never early. So

- ``offset`` follows any lower ``d`` at once;
- it may creep *up* towards ``d`` by at most ``drift_rate`` seconds per second (the two
  crystals drift apart by up to ~1e-4 s/s; 1e-3 leaves a margin), so a backlog, whose
  ``d`` is large, moves it by at most ``drift_rate * stall`` (0.8 ms for a 0.8 s stall);
- a sample's local time is ``t_boot + offset``; its age ``now - (t_boot + offset)``
  excludes the constant part of the transport delay, which no one-way clock can know.

Reboots and jumps: ``time_boot_ms`` going back by more than ``reboot_backstep_s`` is a
new boot (or the 49.7-day uint32 wrap): the estimate restarts from that sample. A smaller
step back, or the same stamp again, is an out-of-order or duplicate sample, refused. A
jump forward (only a corrupt or forged stamp can do that) pulls the offset down; the next
genuine sample is then a large step back and restarts the estimate, so one bad stamp
costs at most one sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class ClockVerdict(Enum):
    OK = "ok"
    REBOOT = "reboot"  # accepted, the estimate restarted from it
    OUT_OF_ORDER = "out_of_order"  # refused: not newer than the last sample


@dataclass(frozen=True, slots=True)
class Mapped:
    verdict: ClockVerdict
    local_time_s: float  # the sample's estimated local monotonic time (nan if refused)


@dataclass(slots=True)
class AutopilotClock:
    """Running estimate of ``local - autopilot`` time (see the module docstring).

    Not thread-safe: the caller serialises :meth:`observe` (the link's state lock).
    """

    drift_rate: float = 1e-3
    reboot_backstep_s: float = 1.0
    offset_s: float | None = None
    last_boot_s: float = 0.0
    last_recv_s: float = 0.0

    def observe(self, boot_s: float, recv_s: float) -> Mapped:
        """Map one sample stamped ``boot_s`` (autopilot s) that arrived at ``recv_s``
        (local monotonic s)."""
        d = recv_s - boot_s
        verdict = ClockVerdict.OK
        if self.offset_s is None:
            self.offset_s = d
        elif boot_s <= self.last_boot_s:
            if self.last_boot_s - boot_s <= self.reboot_backstep_s:
                return Mapped(ClockVerdict.OUT_OF_ORDER, float("nan"))
            self.offset_s = d
            verdict = ClockVerdict.REBOOT
        elif d < self.offset_s:
            self.offset_s = d
        else:
            creep = self.drift_rate * max(0.0, recv_s - self.last_recv_s)
            self.offset_s = min(d, self.offset_s + creep)
        self.last_boot_s = boot_s
        self.last_recv_s = recv_s
        return Mapped(verdict, boot_s + self.offset_s)
