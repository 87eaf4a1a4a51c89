"""The status message (JSON, schema ``apf-mav/status/1``) and operator-command parsing.

Nothing here does I/O; :mod:`apf_mav.companion.reporter` publishes what these build.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

STATUS_SCHEMA = "apf-mav/status/1"


@dataclass(frozen=True, slots=True)
class StatusInputs:
    """Everything the status message reports (one snapshot)."""

    vehicle: str
    stamp_s: float
    state: str
    state_since_s: float
    failsafe_reason: str | None
    mode: str | None
    armed: bool
    target_rate_hz: float
    measured_rate_hz: float
    ticks: int
    overruns: int
    skipped: int
    goal_tracks: int
    obstacle_tracks: int
    fleet_tracks: int
    rejected: dict[str, int]
    estimation: dict[str, int]
    goal_age_s: float | None
    distance_to_goal_m: float | None
    min_clearance_m: float | None
    setpoints_sent: int
    position_ned_m: list[float] | None
    velocity_ned_m_s: list[float] | None
    planner_mode: str | None
    link: dict[str, int] | None = None
    stalls: int = 0
    catchup_skipped: int = 0
    commands: dict[str, Any] | None = None
    intake: dict[str, int] | None = None
    early_ticks: int = 0


def _finite_or_none(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), 4)


def status_message(s: StatusInputs) -> bytes:
    """The status JSON (schema ``apf-mav/status/1``, documented in docs/companion.md)."""
    body: dict[str, Any] = {
        "schema": STATUS_SCHEMA,
        "vehicle": s.vehicle,
        "stamp": s.stamp_s,
        "state": s.state,
        "state_since": s.state_since_s,
        "failsafe_reason": s.failsafe_reason,
        "mode": s.mode,
        "armed": s.armed,
        "loop": {"rate_hz": s.target_rate_hz, "measured_rate_hz": round(s.measured_rate_hz, 2),
                 "ticks": s.ticks, "overruns": s.overruns, "skipped": s.skipped,
                 "stalls": s.stalls, "catchup_skipped": s.catchup_skipped,
                 "early": s.early_ticks},
        "tracks": {"goal": s.goal_tracks, "obstacles": s.obstacle_tracks,
                   "fleet": s.fleet_tracks},
        "intake": s.intake,
        "rejected": dict(s.rejected),
        "estimation": dict(s.estimation),
        "goal_age_s": _finite_or_none(s.goal_age_s),
        "distance_to_goal_m": _finite_or_none(s.distance_to_goal_m),
        "min_clearance_m": _finite_or_none(s.min_clearance_m),
        "planner_mode": s.planner_mode,
        "setpoints_sent": s.setpoints_sent,
        "position_ned_m": s.position_ned_m,
        "velocity_ned_m_s": s.velocity_ned_m_s,
        "link": s.link,
        "commands": s.commands,
    }
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()

