"""The setpoint the vehicle gets: the plan (or a zero / climb stream) as NED 3-vectors.

Pure. A 2-D plan is (north, east); a multicopter flying it holds the take-off altitude
with ``vz = gain * (z_ref - z)`` clipped to the climb limit. Whether acceleration goes
with the velocity is decided once, here (:meth:`VehicleGeometry.from_config`): the
config's ``loop.accel_feedforward`` and the rule of :func:`accel_allowed` (never to an
ArduPilot rover).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from apf_mav.companion.engagement_types import Setpoint
from apf_mav.core.planner import PlanStep
from apf_mav.io.mavlink.protocol import accel_allowed

if TYPE_CHECKING:
    from apf_mav.companion.config import CompanionConfig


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

    @classmethod
    def from_config(cls, cfg: CompanionConfig) -> VehicleGeometry:
        v = cfg.vehicle
        return cls(ndim=v.ndim, multicopter=v.type == "multicopter",
                   hold_alt_m=cfg.engage.takeoff_altitude_m,
                   altitude_gain_1_s=cfg.loop.altitude_gain_1_s,
                   max_climb_m_s=cfg.loop.max_climb_m_s,
                   accel_feedforward=cfg.loop.accel_feedforward and accel_allowed(v.dialect,
                                                                                   v.type))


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
