"""WGS84 latitude, longitude, altitude <-> the autopilot's local NED frame (pymap3d).

The local frame is the autopilot's: its origin is the ``GPS_GLOBAL_ORIGIN`` the autopilot
announces (or, where it sends none, the origin implied by ``HOME_POSITION``), and both
MAVLink messages give that origin's altitude **AMSL** (common.xml). Conversions are exact
on the WGS84 ellipsoid (``pymap3d.geodetic2ned`` / ``ned2geodetic``; vectors through
ECEF with ``enu2uvw`` / ``uvw2enu``), with one stated assumption about heights:

No geoid model is available offline (no EGM grids can be downloaded here), so AMSL
heights cannot be turned into ellipsoidal ones. Heights are therefore handled in one
datum, "AMSL as if it were ellipsoidal", which is exact up to the *change* of the geoid
height between the origin and the point (the constant part cancels): centimetres per km,
under 1 m at 10 km even in mountains. Per altitude reference:

- ``amsl``: used as is (the origin's datum).
- ``relative_home``: ``home altitude AMSL + alt`` (needs ``HOME_POSITION``).
- ``ellipsoid``: ``alt - geoid_height_m``, where ``geoid_height_m`` is the geoid's height
  above the ellipsoid at the origin (``N``, e.g. +48 m at Zurich), which the operator must
  configure; without it such a track is refused (a GNSS receiver's ellipsoidal height can
  differ from AMSL by 100 m or more: PX4's follow_me.md).

A velocity or acceleration given in NED *at the track's position* is rotated into the
origin's NED axes exactly (the axes turn by about ``distance / 6371 km`` radians). A
polygon's vertices (metres, north-east plane at the track) are not rotated: at 10 km from
the origin the axes differ by about 0.1 degree, moving a vertex 10 m away by 1.7 cm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pymap3d

from apf_mav.estimation.types import FloatArray

AltitudeRef = Literal["ellipsoid", "amsl", "relative_home"]
ALTITUDE_REFS: tuple[AltitudeRef, ...] = ("ellipsoid", "amsl", "relative_home")
OriginSource = Literal["gps_global_origin", "home_position", "configured"]

MAX_ABS_LAT_DEG = 90.0
MAX_ABS_LON_DEG = 180.0
ALT_RANGE_M = (-1.0e4, 1.0e5)      # a track's altitude, any reference
GEOID_HEIGHT_RANGE_M = (-120.0, 100.0)  # the geoid's extremes on Earth are -106 m and +85 m
#: PX4 re-announces its origin when it moved by more than this (GPS_GLOBAL_ORIGIN.hpp)
ORIGIN_MIN_DIFF_DEG = 1.0e-7
ORIGIN_MIN_DIFF_ALT_M = 0.001


class GeoError(ValueError):
    """A conversion that cannot be made (the message says why)."""


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The geodetic point of the local NED frame's (0, 0, 0).

    ``lat_deg``, ``lon_deg`` WGS84; ``alt_amsl_m`` metres above mean sea level; ``source``
    which message gave it.
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    source: OriginSource = "gps_global_origin"

    def moved_from(self, other: GeoOrigin | None) -> bool:
        """Whether this origin differs from ``other`` (None: no origin before) by more
        than PX4's re-announce threshold (1e-7 deg, 1 mm)."""
        if other is None:
            return True
        return (abs(self.lat_deg - other.lat_deg) > ORIGIN_MIN_DIFF_DEG
                or abs(self.lon_deg - other.lon_deg) > ORIGIN_MIN_DIFF_DEG
                or abs(self.alt_amsl_m - other.alt_amsl_m) > ORIGIN_MIN_DIFF_ALT_M)


def origin_from_home(lat_deg: float, lon_deg: float, alt_amsl_m: float,
                     home_local_ned_m: tuple[float, float, float]) -> GeoOrigin:
    """The local origin implied by HOME_POSITION: the point whose NED frame puts home at
    its local position (HOME_POSITION.x, y, z; PX4 fills them, ArduPilot sends zeros,
    making home the origin). Found by moving home back by (x, y, z), then correcting for
    the two frames' different axes (a few fixed-point steps: each shrinks the error by
    about distance / 6371 km)."""
    target = np.array(home_local_ned_m, dtype=float)
    lat, lon, alt = lat_deg, lon_deg, alt_amsl_m
    step = -target
    for _ in range(4):
        lat, lon, alt = pymap3d.ned2geodetic(*step, lat, lon, alt)
        got = np.array(pymap3d.geodetic2ned(lat_deg, lon_deg, alt_amsl_m, lat, lon, alt))
        step = got - target  # home lands at `got`: move the origin along the error
        if float(np.max(np.abs(step))) < 1e-6:
            break
    return GeoOrigin(float(lat), float(lon), float(alt), "home_position")


def _ned_basis(lat_deg: float, lon_deg: float) -> FloatArray:
    """(3, 3): rows are the north, east, down unit vectors at (lat, lon) in ECEF."""
    rows = []
    for e, n, u in ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)):
        rows.append(pymap3d.enu2uvw(e, n, u, lat_deg, lon_deg))
    return np.array(rows, dtype=float)


class GeoFrame:
    """The autopilot's local NED frame at ``origin``, and how to read altitudes.

    Parameters
    ----------
    origin : GeoOrigin
    home_alt_amsl_m : float or None
        Home's altitude AMSL (for ``relative_home`` altitudes); None until known.
    geoid_height_m : float or None
        The geoid's height above the WGS84 ellipsoid at the origin (for ``ellipsoid``
        altitudes); None: such altitudes are refused.
    """

    def __init__(self, origin: GeoOrigin, home_alt_amsl_m: float | None = None,
                 geoid_height_m: float | None = None) -> None:
        self.origin = origin
        self.home_alt_amsl_m = home_alt_amsl_m
        self.geoid_height_m = geoid_height_m
        self._basis = _ned_basis(origin.lat_deg, origin.lon_deg)

    def height_m(self, alt_m: float, ref: AltitudeRef) -> float:
        """``alt_m`` of reference ``ref`` in the frame's datum (AMSL). GeoError if it
        cannot be converted."""
        if ref == "amsl":
            return alt_m
        if ref == "relative_home":
            if self.home_alt_amsl_m is None:
                raise GeoError("altitude_ref 'relative_home' needs HOME_POSITION from the "
                               "autopilot (not heard yet)")
            return self.home_alt_amsl_m + alt_m
        if self.geoid_height_m is None:
            raise GeoError("altitude_ref 'ellipsoid' needs [geodetic] geoid_height_m in the "
                           "companion config (no geoid model is available offline)")
        return alt_m - self.geoid_height_m

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float,
               ref: AltitudeRef) -> FloatArray:
        """(3,) local NED metres of a WGS84 point."""
        o = self.origin
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, self.height_m(alt_m, ref),
                                       o.lat_deg, o.lon_deg, o.alt_amsl_m)
        return np.array([n, e, d], dtype=float)

    def from_ned(self, pos_ned_m: FloatArray) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED point (the inverse of
        :meth:`to_ned` for ``amsl``)."""
        o = self.origin
        lat, lon, alt = pymap3d.ned2geodetic(float(pos_ned_m[0]), float(pos_ned_m[1]),
                                             float(pos_ned_m[2]), o.lat_deg, o.lon_deg,
                                             o.alt_amsl_m)
        return float(lat), float(lon), float(alt)

    def rotation_from(self, lat_deg: float, lon_deg: float) -> FloatArray:
        """(3, 3) R with ``v_origin_ned = R @ v_ned_at(lat, lon)``."""
        return np.asarray(self._basis @ _ned_basis(lat_deg, lon_deg).T)

    def rebase_to(self, new: GeoFrame) -> tuple[FloatArray, FloatArray]:
        """The rigid motion from this frame to ``new``: ``p_new = R @ p_old + t`` for
        positions, ``v_new = R @ v_old`` for velocities and accelerations (exact: both
        frames are fixed to the Earth, related through ECEF)."""
        o = self.origin
        t = new.to_ned(o.lat_deg, o.lon_deg, o.alt_amsl_m, "amsl")
        return new.rotation_from(o.lat_deg, o.lon_deg), t


def check_lat_lon(lat_deg: float, lon_deg: float) -> str | None:
    """Why (lat, lon) is not a WGS84 position, or None."""
    if not (math.isfinite(lat_deg) and abs(lat_deg) <= MAX_ABS_LAT_DEG):
        return f"latitude {lat_deg:g} deg is outside [-90, 90]"
    if not (math.isfinite(lon_deg) and abs(lon_deg) <= MAX_ABS_LON_DEG):
        return f"longitude {lon_deg:g} deg is outside [-180, 180]"
    return None
