"""Checks a measurement must pass before it reaches a filter (any caller, not only the codec)."""

from __future__ import annotations

import numpy as np

from apf_mav.estimation import bounds as B
from apf_mav.estimation.types import Measurement


def in_bounds(v: object, bound: float) -> bool:
    """A (3,) numeric array with every |component| <= bound (False for NaN).

    Plain-float comparisons: for three numbers they cost a fraction of a numpy reduction.
    """
    if not (isinstance(v, np.ndarray) and v.shape == (3,) and v.dtype.kind in "fiu"):
        return False
    a, b, c = v.tolist()
    return abs(a) <= bound and abs(b) <= bound and abs(c) <= bound


def invalid_reason(m: Measurement) -> str | None:
    """Why a measurement cannot enter a filter (non-finite, out of bounds), or None."""
    if not (isinstance(m.stamp_s, int | float) and B.MIN_STAMP_S <= m.stamp_s <= B.MAX_STAMP_S):
        return "stamp is not finite or out of range"
    if not in_bounds(m.pos_ned_m, B.MAX_ABS_POSITION_M):
        return "position must be 3 finite numbers within the bounds"
    if not ((m.vel_ned_m_s is None or in_bounds(m.vel_ned_m_s, B.MAX_ABS_VELOCITY_M_S))
            and (m.acc_ned_m_s2 is None
                 or in_bounds(m.acc_ned_m_s2, B.MAX_ABS_ACCELERATION_M_S2))):
        return "velocity and acceleration must be 3 finite numbers within the bounds"
    for name, std, hi in (("position_std", m.pos_std_m, B.MAX_POSITION_STD_M),
                          ("velocity_std", m.vel_std_m_s, B.MAX_VELOCITY_STD_M_S)):
        if std is not None and not B.MIN_STD <= std <= hi:
            return f"{name} must be in [{B.MIN_STD:g}, {hi:g}]"
    return None
