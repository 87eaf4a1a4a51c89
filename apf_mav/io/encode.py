"""Track message encoders (v1 local NED, v2 global): objects and UTF-8 JSON bytes.

Each ``encode_*`` checks its result with the decoder's own rules
(:func:`apf_mav.io.codec.check_track`) and raises ``ValueError`` naming the field, so what
it returns is what a receiver accepts (apart from the stamp's age and, for a global
track, the receiver's origin). Local tracks stay version 1, so a v1 receiver reads them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from apf_mav.estimation.types import FloatArray, Measurement
from apf_mav.io.codec import SCHEMA_V1, SCHEMA_V2, check_track


def _raise_problem(obj: dict[str, Any]) -> None:
    problem = check_track(obj)
    if problem is not None:
        raise ValueError(problem)


def _listify(name: str, value: Sequence[float] | FloatArray | None,
             length: int = 3) -> list[float] | None:
    if value is None:
        return None
    out = [float(v) for v in np.asarray(value, dtype=float).reshape(-1)]
    if len(out) != length or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: expected {length} finite numbers, got {value!r}")
    return out


def track_object(id: str, role: str, position: Sequence[float] | FloatArray,
                 velocity: Sequence[float] | FloatArray | None = None,
                 acceleration: Sequence[float] | FloatArray | None = None,
                 stamp: float | None = None, position_std: float | None = None,
                 velocity_std: float | None = None,
                 shape: dict[str, Any] | None = None) -> dict[str, Any]:
    """The v1 JSON object for one track (see :func:`encode_track`), for building batches."""
    obj: dict[str, Any] = {"schema": SCHEMA_V1, "id": id, "role": role, "frame": "local_ned",
                           "position": _listify("position", position)}
    for name, vec in (("velocity", velocity), ("acceleration", acceleration)):
        if vec is not None:
            obj[name] = _listify(name, vec)
    for name, val in (("stamp", stamp), ("position_std", position_std),
                      ("velocity_std", velocity_std)):
        if val is not None:
            obj[name] = float(val)
    if shape is not None:
        obj["shape"] = shape
    return obj


def encode_track(id: str, role: str, position: Sequence[float] | FloatArray,
                 velocity: Sequence[float] | FloatArray | None = None,
                 acceleration: Sequence[float] | FloatArray | None = None,
                 stamp: float | None = None, position_std: float | None = None,
                 velocity_std: float | None = None,
                 shape: dict[str, Any] | None = None) -> bytes:
    """Encode one track as a v1 message (UTF-8 JSON bytes).

    Parameters
    ----------
    id : str
        1-64 characters.
    role : {'goal', 'obstacle'}
    position, velocity, acceleration : 3 numbers
        Local NED metres, m/s, m/s^2.
    stamp : float, optional
        UNIX epoch seconds; the receiver uses its receive time if omitted.
    position_std, velocity_std : float, optional
        1-sigma noise (m, m/s), > 0.
    shape : dict, optional
        ``{"type": "sphere", "radius": r}`` or ``{"type": "polygon", "vertices": [[x, y],
        ...]}`` (convex, relative to position).

    Raises
    ------
    ValueError
        If the result would not pass :func:`decode` (apart from the stamp's age): the
        message says which field is wrong.
    """
    obj = track_object(id, role, position, velocity, acceleration, stamp, position_std,
                       velocity_std, shape)
    _raise_problem(obj)
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def global_track_object(id: str, role: str, lat_deg: float, lon_deg: float, alt_m: float,
                        altitude_ref: str, velocity: Sequence[float] | FloatArray | None = None,
                        acceleration: Sequence[float] | FloatArray | None = None,
                        stamp: float | None = None, position_std: float | None = None,
                        velocity_std: float | None = None,
                        shape: dict[str, Any] | None = None) -> dict[str, Any]:
    """The v2 JSON object of a global track: WGS84 ``[lat_deg, lon_deg, alt_m]`` with its
    ``altitude_ref`` (``ellipsoid``, ``amsl`` or ``relative_home``); velocity and
    acceleration NED at the track (m/s, m/s^2). See :func:`encode_global_track`."""
    obj = track_object(id, role, (lat_deg, lon_deg, alt_m), velocity, acceleration, stamp,
                       position_std, velocity_std, shape)
    obj.update(schema=SCHEMA_V2, frame="global", altitude_ref=altitude_ref)
    return obj


def encode_global_track(id: str, role: str, lat_deg: float, lon_deg: float, alt_m: float,
                        altitude_ref: str, velocity: Sequence[float] | FloatArray | None = None,
                        acceleration: Sequence[float] | FloatArray | None = None,
                        stamp: float | None = None, position_std: float | None = None,
                        velocity_std: float | None = None,
                        shape: dict[str, Any] | None = None) -> bytes:
    """Encode one global track as a v2 message (UTF-8 JSON bytes).

    Raises
    ------
    ValueError
        If the receiver would refuse it whatever its origin (a field out of range, an
        unknown altitude reference): the message names the field.
    """
    obj = global_track_object(id, role, lat_deg, lon_deg, alt_m, altitude_ref, velocity,
                              acceleration, stamp, position_std, velocity_std, shape)
    _raise_problem(obj)
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def encode_batch(tracks: Sequence[dict[str, Any]]) -> bytes:
    """Encode ``{"tracks": [...]}`` from objects made by :func:`track_object`."""
    return json.dumps({"tracks": list(tracks)}, separators=(",", ":"),
                      allow_nan=False).encode()


def measurement_to_json(m: Measurement) -> dict[str, Any]:
    """A decoded measurement back as a v1 JSON object, in local NED (what ``tracks echo``
    prints; a global track shows where the receiver placed it)."""
    shape: dict[str, Any] | None = None
    if m.shape is not None and m.shape[0] == "sphere":
        shape = {"type": "sphere", "radius": float(m.shape[1])}
    elif m.shape is not None:
        shape = {"type": "polygon", "vertices": np.asarray(m.shape[1]).tolist()}
    return track_object(m.track_id, m.role, m.pos_ned_m, m.vel_ned_m_s, m.acc_ned_m_s2,
                        m.stamp_s, m.pos_std_m, m.vel_std_m_s, shape)
