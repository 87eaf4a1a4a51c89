"""What crosses the estimation boundary: measurements in, estimates out.

Frames and units: local NED metres (north, east, down), seconds on the UNIX epoch.
2-D work uses (x, y) = (north, east); 3-vectors are carried throughout and the filter
uses their first ``ndim`` components.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
Role = Literal["goal", "obstacle"]
Status = Literal["tentative", "confirmed", "coasting"]
#: ``None`` (a point), ``("sphere", radius_m)`` or ``("polygon", vertices (v, 2))``.
Shape = tuple[str, float] | tuple[str, FloatArray] | None


@dataclass(frozen=True, slots=True)
class Measurement:
    """One validated track measurement (the codec builds these; shapes already checked).

    Attributes
    ----------
    track_id : str
        The publisher's id for the object, 1-64 characters.
    role : {'goal', 'obstacle'}
    stamp_s : float
        Measurement time, UNIX epoch seconds (the receive time if the message had none).
    pos_ned_m : ndarray (3,)
        Position, local NED metres.
    vel_ned_m_s, acc_ned_m_s2 : ndarray (3,) or None
        Measured velocity (m/s) and acceleration (m/s^2), when the source gives them.
    pos_std_m, vel_std_m_s : float or None
        1-sigma measurement noise per axis; ``None`` takes the configured default.
    shape : None, ("sphere", r) or ("polygon", vertices (v, 2))
        Vertices are metres relative to ``pos_ned_m`` in the (north, east) plane.
    source_key : str or None
        The Zenoh key the sample arrived on (tracks are identified per source).
    """

    track_id: str
    role: Role
    stamp_s: float
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray | None = None
    acc_ned_m_s2: FloatArray | None = None
    pos_std_m: float | None = None
    vel_std_m_s: float | None = None
    shape: Shape = None
    source_key: str | None = None


@dataclass(frozen=True, slots=True)
class TrackEstimate:
    """A track's filtered state predicted to ``stamp_s``.

    Attributes
    ----------
    track_id, role : str
        As in the measurements.
    stamp_s : float
        The time the state is predicted to (UNIX epoch seconds), usually the planner tick.
    pos_ned_m, vel_ned_m_s, acc_ned_m_s2 : ndarray (3,)
        Estimated position (m), velocity (m/s), acceleration (m/s^2), local NED. In 2-D
        mode the down component is the last measured one, with zero rates.
    pos_cov : ndarray (3, 3)
        Position covariance (m^2).
    status : {'tentative', 'confirmed', 'coasting'}
        Tentative until M of N updates; coasting when not updated for the coast timeout.
    radius_m : float
        Effective radius for the planner: the shape's radius (0 for a point or polygon)
        plus ``k_sigma`` times the largest position standard deviation.
    polygon : ndarray (v, 2) or None
        The convex polygon's vertices relative to ``pos_ned_m``, when the shape is one.
    age_s : float
        Time since the last accepted measurement (``stamp_s`` minus its stamp).
    source_key : str or None
        The Zenoh key of the source.
    """

    track_id: str
    role: Role
    stamp_s: float
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    acc_ned_m_s2: FloatArray
    pos_cov: FloatArray
    status: Status
    radius_m: float
    polygon: FloatArray | None
    age_s: float
    source_key: str | None = None
