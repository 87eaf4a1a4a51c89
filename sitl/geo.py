"""The mock autopilot's geodetic frame: home, the announced local origin, the EKF reset.

The mock flies in a frame whose (0, 0, 0) is home (the ``[autopilot.home]`` point; its
truth, the world's scenario and the guidance all use it). What it *reports* in
LOCAL_POSITION_NED is relative to its local origin, announced in GPS_GLOBAL_ORIGIN: at
boot the origin is home, so the two agree. An origin reset (PX4 takes
SET_GPS_GLOBAL_ORIGIN at any time, like its EKF2 after a reset; ArduPilot only while no
origin is set, i.e. never here) moves the origin: the reported position then jumps by
the offset while the vehicle stays where it is, as a real EKF origin reset does.

The offset is home's position in the origin's frame (pymap3d, WGS84; also what PX4
reports in HOME_POSITION.x/y/z). The axes of the two frames differ by a rotation of about
1.6e-4 rad per km between them, which the mock ignores (velocities are reported
unrotated); the companion's own re-base (:meth:`apf_mav.estimation.TrackTable
.rebase_global`) is exact and tested apart.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pymap3d

from apf_mav.io.encode import global_track_object
from apf_mav.io.globaltrack import GeoFrame, GeoOrigin
from sitl.autopilot_config import HomeConfig
from sitl.dynamics import Vec
from sitl.sensor import TrackSample


class MockGeo:
    """Home, the local origin (``origin`` = (lat_deg, lon_deg, alt_amsl_m)) and the
    offset between the mock's home frame and the reported local frame. ``version``
    counts origin changes (an on-change stream compares it)."""

    def __init__(self, home: HomeConfig) -> None:
        self.home = (home.lat_deg, home.lon_deg, home.alt_m)
        self.origin = self.home
        self.offset_ned_m: Vec = np.zeros(3)
        self.version = 0

    def set_origin(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """A new local origin (an EKF origin reset)."""
        self.origin = (float(lat_deg), float(lon_deg), float(alt_amsl_m))
        n, e, d = pymap3d.geodetic2ned(*self.home, *self.origin)
        self.offset_ned_m = np.array([n, e, d], dtype=float)
        self.version += 1

    def reported(self, pos_home_ned_m: Vec) -> Vec:
        """A home-frame position as LOCAL_POSITION_NED reports it (origin frame)."""
        return np.asarray(pos_home_ned_m, dtype=float) + self.offset_ned_m

    def internal(self, pos_local_ned_m: Vec) -> Vec:
        """A reported-frame position (a position target) in the home frame."""
        return np.asarray(pos_local_ned_m, dtype=float) - self.offset_ned_m

    def global_of(self, pos_home_ned_m: Vec) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a home-frame position (exact, WGS84)."""
        p = pos_home_ned_m
        lat, lon, alt = pymap3d.ned2geodetic(float(p[0]), float(p[1]), float(p[2]), *self.home)
        return float(lat), float(lon), float(alt)


def home_frame(home: HomeConfig) -> GeoFrame:
    """The local frame whose origin is ``home`` (the mock's origin at boot)."""
    return GeoFrame(GeoOrigin(home.lat_deg, home.lon_deg, home.alt_m, "configured"),
                    home_alt_amsl_m=home.alt_m)


def global_track(ms: TrackSample, shape: dict[str, Any] | None, frame: GeoFrame,
                 altitude_ref: str) -> dict[str, Any]:
    """A world sample (home-frame NED) as a v2 global track object: its WGS84 point,
    the altitude by ``altitude_ref`` (``amsl``, or ``relative_home``: above home, the
    frame's origin), its velocity rotated into NED at the point (exact)."""
    lat, lon, alt = frame.from_ned(ms.pos_ned_m)
    if altitude_ref == "relative_home":
        alt -= frame.origin.alt_amsl_m
    vel = None
    if ms.vel_ned_m_s is not None:
        vel = frame.rotation_from(lat, lon).T @ np.asarray(ms.vel_ned_m_s, dtype=float)
    return global_track_object(ms.track_id, ms.role, lat, lon, alt, altitude_ref,
                               velocity=vel, stamp=ms.stamp_s,
                               position_std=ms.position_std_m,
                               velocity_std=ms.velocity_std_m_s, shape=shape)
