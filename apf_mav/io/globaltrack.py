"""Track message v2's global frame: WGS84 positions turned into the vehicle's local NED.

A v2 track with ``"frame": "global"`` gives ``position = [lat_deg, lon_deg, alt_m]`` with
``altitude_ref`` one of ``ellipsoid``, ``amsl``, ``relative_home``; its ``velocity`` and
``acceleration`` (if given) are NED at the track's position (m/s, m/s^2), its shape as in
v1 (metres). The codec checks the fields' types and ranges first, exactly as for a local
track, then :func:`to_local` converts with the receiver's :class:`GeoFrame` (the
autopilot's origin): the position must then lie within the local bounds (1000 km of the
origin). Without a frame the track is *held back* (:class:`Held`): not an error of the
message, the receiver does not know the origin yet (the daemon counts these apart).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from apf_mav.estimation import bounds as B
from apf_mav.estimation.geodetic import (
    ALT_RANGE_M,
    ALTITUDE_REFS,
    AltitudeRef,
    GeoError,
    GeoFrame,
    GeoOrigin,
)
from apf_mav.estimation.types import FloatArray
from apf_mav.io.fields import Reject, choice, json_type, number

__all__ = ["GeoFrame", "GeoOrigin", "Held", "geodetic_position", "to_local"]

NO_ORIGIN = ("global track held back: no local origin yet (the autopilot has sent no "
             "GPS_GLOBAL_ORIGIN or HOME_POSITION)")


class Held(Reject):
    """A global track that cannot be placed yet (no origin, no home altitude)."""


def geodetic_position(obj: dict[str, Any]) -> tuple[float, float, float, AltitudeRef]:
    """``position`` as (lat_deg, lon_deg, alt_m) and ``altitude_ref``, range checked."""
    value = obj["position"]
    if not isinstance(value, list):
        raise Reject(f"position: expected a list of [lat, lon, alt], got {json_type(value)}")
    if len(value) != 3:
        raise Reject(f"position: expected 3 numbers [lat, lon, alt], got {len(value)}")
    lat = number(value[0], "position[0] (latitude)", -90.0, 90.0, "deg")
    lon = number(value[1], "position[1] (longitude)", -180.0, 180.0, "deg")
    alt = number(value[2], "position[2] (altitude)", *ALT_RANGE_M, "m")
    if obj.get("altitude_ref") is None:
        raise Reject("altitude_ref: required for frame 'global' (one of "
                     f"{', '.join(ALTITUDE_REFS)})")
    ref = choice(obj["altitude_ref"], "altitude_ref", "altitude reference", ALTITUDE_REFS)
    return lat, lon, alt, ref  # type: ignore[return-value]


def to_local(frame: GeoFrame | None, geo: tuple[float, float, float, AltitudeRef],
             vel: FloatArray | None, acc: FloatArray | None,
             ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
    """Local NED position, velocity and acceleration of a checked global track."""
    if frame is None:
        raise Held(NO_ORIGIN)
    lat, lon, alt, ref = geo
    try:
        pos = frame.to_ned(lat, lon, alt, ref)
    except GeoError as exc:
        if ref == "relative_home":
            raise Held(f"global track held back: {exc}") from None
        raise Reject(str(exc)) from None
    far = float(np.max(np.abs(pos)))
    if not far <= B.MAX_ABS_POSITION_M:
        raise Reject(f"position: {far:.4g} m from the local origin along one axis (at most "
                     f"{B.MAX_ABS_POSITION_M:g} m)")
    if vel is None and acc is None:
        return pos, None, None
    rot = frame.rotation_from(lat, lon)
    return (pos, None if vel is None else rot @ vel, None if acc is None else rot @ acc)
