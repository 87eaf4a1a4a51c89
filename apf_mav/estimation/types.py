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
    from_global : bool
        The message gave WGS84 coordinates, converted to local NED by the receiver with
        the autopilot's origin (:mod:`apf_mav.estimation.geodetic`): such a track moves
        with the frame when the origin changes (:meth:`TrackTable.rebase_global`).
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
    from_global: bool = False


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


#: The names behind the codes of :attr:`TrackSnapshot.status` and ``roles``.
STATUS_NAMES: tuple[Status, ...] = ("tentative", "confirmed", "coasting")
ROLE_NAMES: tuple[Role, ...] = ("goal", "obstacle")
ObjectArray = npt.NDArray[np.object_]


@dataclass(frozen=True, slots=True)
class TrackSnapshot:
    """Every live track predicted to ``t_s``, as stacked arrays (one row per track).

    Built once per tick by :meth:`TrackTable.snapshot` without a Python object per track.
    Rows are in the table's storage order (creation order until a deletion moves the
    last track into the freed row). All arrays are the snapshot's own (copies).

    Attributes
    ----------
    t_s : float
        The time everything is predicted to (UNIX epoch seconds).
    ids, source_keys : ndarray (N,) of object
        Track ids (str) and the Zenoh key each came on (str or None).
    roles, status : ndarray (N,) of str
        ``'goal'``/``'obstacle'``; ``'tentative'``/``'confirmed'``/``'coasting'``
        (vectorised comparisons work: ``snap.roles == 'goal'``).
    pos_ned_m, vel_ned_m_s, acc_ned_m_s2 : ndarray (N, 3)
        Local NED; in 2-D mode the down position is the last measured one, rates 0.
    pos_sigma_m : ndarray (N,)
        Largest position standard deviation over the filtered axes (they are equal).
    radius_m : ndarray (N,)
        Shape radius (0 for a point or polygon) + ``k_sigma * pos_sigma_m``.
    polygons : ndarray (N,) of object
        The (v, 2) vertices relative to the position, or None.
    has_polygons : bool
        Whether any row has a polygon.
    age_s : ndarray (N,)
        ``t_s`` minus the stamp of the last accepted measurement.
    """

    t_s: float
    ids: ObjectArray
    roles: npt.NDArray[np.str_]
    source_keys: ObjectArray
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    acc_ned_m_s2: FloatArray
    pos_sigma_m: FloatArray
    radius_m: FloatArray
    polygons: ObjectArray
    has_polygons: bool
    status: npt.NDArray[np.str_]
    age_s: FloatArray

    def __len__(self) -> int:
        return int(self.age_s.shape[0])

    @classmethod
    def empty(cls, t_s: float) -> TrackSnapshot:
        z3, z = np.zeros((0, 3)), np.zeros(0)
        obj = np.empty(0, dtype=object)
        return cls(t_s, obj, np.zeros(0, dtype="<U8"), obj.copy(), z3, z3.copy(), z3.copy(),
                   z, z.copy(), obj.copy(), False, np.zeros(0, dtype="<U9"),
                   z.copy())
