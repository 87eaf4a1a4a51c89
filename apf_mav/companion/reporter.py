"""The tick's reports: the status JSON and our own fleet track, each at its own rate.

:class:`Reporter` decides when each is due (on the tick's own clock reading), builds it
from the tick's inputs and outputs, and puts it on a :class:`Publish` sink: a Zenoh
publisher online, a list offline. It never blocks the tick (Zenoh publishers drop rather
than wait when congested).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.loop import Every
from apf_mav.companion.status import StatusInputs, status_message
from apf_mav.companion.tick import Tick, TickInputs, TickOutputs
from apf_mav.io.encode import encode_track
from apf_mav.io.mavlink import LinkStats


class Publish(Protocol):
    """Somewhere to put one message (``zenoh_io.TrackPublisher`` is one)."""

    def put(self, payload: bytes) -> None: ...


class Collect:
    """A :class:`Publish` sink that keeps every payload (offline runs, tests)."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(payload)


def link_counts(stats: LinkStats | None) -> dict[str, int] | None:
    """The link counters the status shows (every one, hostile-input reasons included)."""
    return None if stats is None else stats.as_dict()


class Reporter:
    """Status at ``status.rate_hz`` and, with ``status.fleet_publish``, our own vehicle as
    a track (role obstacle, a sphere of the robot radius, stamped with the telemetry's
    time) at ``status.fleet_rate_hz`` while the position is fresh."""

    def __init__(self, cfg: CompanionConfig, status_out: Publish,
                 fleet_out: Publish | None = None) -> None:
        self.cfg = cfg
        self.status_out = status_out
        self.fleet_out = fleet_out if cfg.status.fleet_publish else None
        self._radius_m = cfg.planner_config.vehicle.robot_radius_m
        self._status_due = Every(1.0 / cfg.status.rate_hz)
        self._fleet_due = Every(1.0 / cfg.status.fleet_rate_hz)
        self._early = 0  # early ticks (a new sample before the deadline) seen so far

    def report(self, tick: Tick, inp: TickInputs, out: TickOutputs,
               stats: Callable[[], LinkStats | None] = lambda: None) -> None:
        """Publish what is due this tick; ``stats`` gives the link's counters (read only
        when a status goes out)."""
        now, tel = inp.clock, inp.telemetry
        self._early += inp.info.early
        fresh = (tel is not None and out.position_ok
                 and tel.position_age_s <= self.cfg.failsafe.telemetry_stale_s)
        if self.fleet_out is not None and fresh and tel is not None \
                and self._fleet_due.due(now.mono_s):
            self.fleet_out.put(encode_track(
                id=tick.vehicle, role="obstacle", position=tel.pos_ned_m,
                velocity=tel.vel_ned_m_s, stamp=now.wall_s - tel.position_age_s,
                shape={"type": "sphere", "radius": self._radius_m}))
        if self._status_due.due(now.mono_s):
            self.status_out.put(status_message(self.status(tick, inp, out, stats())))

    def status(self, tick: Tick, inp: TickInputs, out: TickOutputs,
               stats: LinkStats | None) -> StatusInputs:
        """The status snapshot of this tick (documented in docs/companion.md)."""
        now, tel, view, d = inp.clock, inp.telemetry, out.view, out.decision
        n = tick.ndim
        dist = None
        if tel is not None and out.position_ok and view.goal_pos_ned_m is not None:
            dist = float(np.linalg.norm(tel.pos_ned_m[:n] - view.goal_pos_ned_m[:n]))
        shown = tick.shown_plan(out)
        intake = tick.intake
        return StatusInputs(
            vehicle=tick.vehicle, stamp_s=now.wall_s, state=d.state.value,
            # wall time of the state change, from the tick's own (monotonic, wall) pair
            state_since_s=now.wall_s - (now.mono_s - tick.machine.state.since_s),
            failsafe_reason=d.reason, mode=tel.mode if tel else None,
            armed=bool(tel.armed) if tel else False, target_rate_hz=self.cfg.loop.rate_hz,
            measured_rate_hz=tick.rate.rate_hz(), ticks=inp.info.index + 1,
            overruns=inp.info.overruns_total, skipped=inp.info.skipped_total,
            goal_tracks=view.goal_tracks, obstacle_tracks=view.obstacle_tracks,
            fleet_tracks=view.fleet_tracks, rejected=dict(intake.rejected),
            estimation=dict(intake.table.counters), goal_age_s=intake.goal_age_s(now.wall_s),
            distance_to_goal_m=dist,
            min_clearance_m=shown.min_clearance_m if shown is not None else None,
            setpoints_sent=tick.setpoints_sent,
            position_ned_m=_rounded(tel.pos_ned_m) if tel and out.position_ok else None,
            velocity_ned_m_s=_rounded(tel.vel_ned_m_s) if tel and out.position_ok else None,
            planner_mode=shown.mode if shown is not None else None, link=link_counts(stats),
            stalls=tick.stalls, catchup_skipped=tick.catchup_skipped,
            commands=intake.authority.as_dict(),
            intake=intake_counts(inp, intake.counts), early_ticks=self._early)


def intake_counts(inp: TickInputs, counts: dict[str, int]) -> dict[str, int]:
    """Where every track sample went: the source's inbox (``received``, ``taken``,
    ``superseded``, ``overflow``, ``pending``, when the source counts) and the intake's
    (``accepted`` tracks, ``coalesced``, ``own``); the rest is in ``rejected``."""
    inbox = inp.drained.inbox
    return {**(inbox.as_dict() if inbox is not None else {}), **counts}


def _rounded(v: np.ndarray) -> list[float]:
    return [round(float(x), 3) for x in v]
