"""SET_POSITION_TARGET_LOCAL_NED as the mock autopilot reads it (pure functions).

The type_mask's ignore bits become NaN components; BODY frames are rotated by the
heading (and BODY_OFFSET / LOCAL_OFFSET positions are relative to the vehicle); a
rover keeps only the horizontal components. A NaN in a used field is taken as "not
given" (as PX4 does) and reported, so the counters can flag a client that sends NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apf_mav.io.mavlink import protocol as modes
from sitl.dynamics import Vec, VehicleState

_TM = modes.TypeMask
_BODY = (modes.MAV_FRAME_BODY_NED, modes.MAV_FRAME_BODY_OFFSET_NED)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A target in local NED; NaN marks a component not given."""

    pos_ned_m: Vec
    vel_ned_m_s: Vec
    acc_ned_m_s2: Vec
    yaw_rad: float | None
    received_s: float
    hold_pos_ned_m: Vec  # where the vehicle was: axes with nothing given hold this
    expires: bool = True  # False for the stop target GUID_TIMEOUT installs
    yaw_rate_rad_s: float | None = None

    @property
    def has_vel_or_acc(self) -> bool:
        return bool(np.any(np.isfinite(self.vel_ned_m_s))
                    or np.any(np.isfinite(self.acc_ned_m_s2)))

    @staticmethod
    def stop(state: VehicleState, now_s: float) -> Setpoint:
        """Zero velocity, never expiring (what GUID_TIMEOUT leaves)."""
        nan = np.full(3, math.nan)
        return Setpoint(nan, np.zeros(3), nan.copy(), None, now_s, state.pos_ned_m.copy(),
                        expires=False)

    @staticmethod
    def hold(pos_ned_m: Vec, now_s: float) -> Setpoint:
        """A position target at ``pos_ned_m``."""
        nan = np.full(3, math.nan)
        return Setpoint(pos_ned_m, nan, nan.copy(), None, now_s, pos_ned_m.copy())


@dataclass(frozen=True, slots=True)
class ParsedTarget:
    """The outcome of :func:`parse_target`: a setpoint, or why there is none."""

    setpoint: Setpoint | None
    reason: str | None
    nan_in_used_field: bool


def accel_used(type_mask: int) -> bool:
    return (type_mask & modes.ACCEL_IGNORE_BITS) != modes.ACCEL_IGNORE_BITS


def check_frame_and_force(type_mask: int, frame: int, frames: frozenset[int]) -> str | None:
    """Why a target is dropped before it is read (frame not taken, FORCE with accel)."""
    if frame not in frames:
        return f"frame {frame} not supported (use one of {sorted(frames)})"
    if type_mask & _TM.FORCE and accel_used(type_mask):
        return "FORCE with acceleration is not supported"
    return None


def parse_target(mask: int, frame: int, pos: Vec, vel: Vec, acc: Vec, yaw: float,
                 state: VehicleState, horizontal_only: bool, now_s: float,
                 yaw_rate: float = math.nan) -> ParsedTarget:
    """Read one target with the (already autopilot-adjusted) type_mask ``mask``."""
    p = _masked(pos, mask, (_TM.IGNORE_PX, _TM.IGNORE_PY, _TM.IGNORE_PZ))
    v = _masked(vel, mask, (_TM.IGNORE_VX, _TM.IGNORE_VY, _TM.IGNORE_VZ))
    a = _masked(acc, mask, (_TM.IGNORE_AX, _TM.IGNORE_AY, _TM.IGNORE_AZ))
    ignored = bin(mask & (modes.POSITION_IGNORE_BITS | modes.VELOCITY_IGNORE_BITS
                          | modes.ACCEL_IGNORE_BITS)).count("1")
    allv = np.concatenate((p, v, a))
    nan_used = int(np.isnan(allv).sum()) > ignored
    if np.isinf(allv).any():
        return ParsedTarget(None, "infinite value in a used field", nan_used)
    if horizontal_only:
        p[2], v[2], a[:] = math.nan, math.nan, math.nan
    if frame in _BODY:
        p, v, a = _body_to_ned(state, p, v, a)
    elif frame == modes.MAV_FRAME_LOCAL_OFFSET_NED:
        p = state.pos_ned_m + p
    yaw_sp = None if mask & _TM.IGNORE_YAW or not math.isfinite(yaw) else float(yaw)
    rate_sp = None if mask & _TM.IGNORE_YAW_RATE or not math.isfinite(yaw_rate) \
        else float(yaw_rate)
    sp = Setpoint(p, v, a, yaw_sp, now_s, state.pos_ned_m.copy(), yaw_rate_rad_s=rate_sp)
    if not (np.any(np.isfinite(p)) or sp.has_vel_or_acc):
        return ParsedTarget(None, "nothing to follow: every field ignored", nan_used)
    return ParsedTarget(sp, None, nan_used)


def _masked(values: Vec, mask: int, bits: tuple[int, int, int]) -> Vec:
    out = np.array(values, dtype=np.float64)
    for i, bit in enumerate(bits):
        if mask & bit:
            out[i] = math.nan
    return out


def _body_to_ned(state: VehicleState, p: Vec, v: Vec, a: Vec) -> tuple[Vec, Vec, Vec]:
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)

    def rot(x: Vec) -> Vec:
        return np.array([c * x[0] - s * x[1], s * x[0] + c * x[1], x[2]])

    return state.pos_ned_m + rot(p), rot(v), rot(a)
