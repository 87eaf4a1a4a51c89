"""Pure pieces of the loop's output: the setpoint vectors, the fleet track, the status JSON.

Nothing here does I/O; :mod:`apf_mav.companion.service` sends what these build.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.companion.engagement import Setpoint
from apf_mav.core.planner import PlanStep

STATUS_SCHEMA = "apf-mav/status/1"


@dataclass(frozen=True, slots=True)
class VehicleGeometry:
    """How the plan maps onto the vehicle.

    ``ndim``: the plan's dimensions (2: north, east); ``multicopter``: a 2-D plan then
    holds ``hold_alt_m`` (metres above home) with ``vz = gain * (z_ref - z)`` clipped to
    ``max_climb_m_s``; ``accel_feedforward``: send the plan's acceleration too.
    """

    ndim: int
    multicopter: bool
    hold_alt_m: float
    altitude_gain_1_s: float
    max_climb_m_s: float
    accel_feedforward: bool


def hold_altitude_vz(geom: VehicleGeometry, z_ned_m: float) -> float:
    """Vertical velocity (NED, m/s, positive down) that holds ``hold_alt_m``."""
    z_ref = -geom.hold_alt_m
    return float(np.clip(geom.altitude_gain_1_s * (z_ref - z_ned_m), -geom.max_climb_m_s,
                         geom.max_climb_m_s))


def setpoint_vectors(kind: Setpoint, plan: PlanStep | None, pos_ned_m: np.ndarray,
                     geom: VehicleGeometry) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The (velocity, acceleration or None) NED 3-vectors to send, or None to send nothing.

    ``FIELD`` needs ``plan``; a 2-D multicopter's vz holds the altitude. ``CLIMB`` is zero
    horizontal velocity with the altitude hold (zero for a rover). ``ZERO`` is all zero.
    Raises ``ValueError`` if the result would not be finite (the caller then brakes).
    """
    if kind == Setpoint.NONE:
        return None
    vel = np.zeros(3)
    acc: np.ndarray | None = None
    z = float(pos_ned_m[2])
    if kind == Setpoint.FIELD:
        if plan is None:
            raise ValueError("a field setpoint needs this tick's plan")
        n = geom.ndim
        vel[:n] = plan.vel_cmd_m_s
        if geom.accel_feedforward:
            acc = np.zeros(3)
            acc[:n] = plan.acc_cmd_m_s2
        if n == 2 and geom.multicopter:
            vel[2] = hold_altitude_vz(geom, z)
    elif kind == Setpoint.CLIMB and geom.multicopter:
        vel[2] = hold_altitude_vz(geom, z)
    if not np.all(np.isfinite(vel)) or (acc is not None and not np.all(np.isfinite(acc))):
        raise ValueError(f"non-finite setpoint vel={vel.tolist()}")
    return vel, acc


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
                 "ticks": s.ticks, "overruns": s.overruns, "skipped": s.skipped},
        "tracks": {"goal": s.goal_tracks, "obstacles": s.obstacle_tracks,
                   "fleet": s.fleet_tracks},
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
    }
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()

