"""Track message v1 codec: strict JSON decoding with a precise reason for every rejection.

The wire format (``../shared/DESIGN.md``, schema ``apf_mav/schemas/track-v1.json``) is a
UTF-8 JSON object, one track per Zenoh sample, or a batch ``{"tracks": [...]}``.
:func:`decode` checks, in this order, and stops at the first failure of each track:

1. before parsing: payload size (``CodecLimits.max_payload_bytes``) and nesting depth
   (``max_depth``); then UTF-8, JSON syntax, no NaN/Infinity literals, no number
   overflowing to infinity, no duplicate keys (:mod:`apf_mav.io.strictjson`);
2. structure, types and physical ranges (:mod:`apf_mav.estimation.bounds`), exactly as
   the JSON Schema says (which the tests check);
3. what a schema cannot say: strictly convex, simple polygons (:mod:`apf_mav.io.shapes`);
   stamps no further in the future than the skew budget and no older than the maximum
   age.

A batch gives one :class:`Decoded` per element (a bad element does not spoil the good
ones); an unparseable sample gives one rejected :class:`Decoded`. :func:`decode` is total:
it never raises, whatever the bytes (fuzzed in ``tests/property/test_fuzz_inputs.py``).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.estimation import bounds as B
from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.types import FloatArray, Measurement, Role, Shape
from apf_mav.io.fields import (
    VECTOR_BOUNDS,
    Reject,
    choice,
    json_type,
    number,
    optional_std,
    optional_vector,
    vector,
)
from apf_mav.io.shapes import is_convex, polygon_problem
from apf_mav.io.strictjson import StrictJsonError, loads_strict

log = logging.getLogger(__name__)
__all__ = ["CodecLimits", "Decoded", "decode", "encode_batch", "encode_track", "is_convex",
           "measurement_to_json", "polygon_problem", "track_object"]

SCHEMA_V1 = "apf-mav/track/1"
FRAMES = ("local_ned",)
ROLES = ("goal", "obstacle")
TRACK_FIELDS = ("schema", "id", "role", "stamp", "frame", "position", "velocity",
                "acceleration", "position_std", "velocity_std", "shape")
ID_MAX_CHARS = 64


@dataclass(frozen=True, slots=True)
class CodecLimits:
    """Limits applied while decoding.

    Attributes
    ----------
    max_payload_bytes : int
        Larger samples are rejected before parsing.
    max_batch : int
        Most tracks in one ``{"tracks": [...]}`` batch.
    max_vertices : int
        Most vertices of a polygon shape.
    max_depth : int
        Deepest JSON nesting, checked on the bytes before parsing (a batch of polygons
        needs 6).
    skew_budget_s : float
        A stamp more than this many seconds ahead of the receive clock is rejected.
    max_age_s : float
        A stamp more than this many seconds behind the receive clock is rejected.
    """

    max_payload_bytes: int = 65536
    max_batch: int = 256
    max_vertices: int = 64
    max_depth: int = 8
    skew_budget_s: float = 0.5
    max_age_s: float = 5.0

    @classmethod
    def for_estimation(cls, config: EstimationConfig) -> CodecLimits:
        """Limits whose skew budget and maximum age are the estimation config's.

        Build it once where the config is read (the daemon does) and pass it to every
        :func:`decode`: the table's and the codec's stamp checks then agree. The maximum
        age is ``min(max_age_s, delete_after_s)``: an older measurement would make a track
        that the next prune deletes (issue 12 item 9: stamps lagging 3-5 s were accepted,
        then deleted every tick, unseen); it is refused at decode with its reason instead.
        """
        return cls(skew_budget_s=config.skew_budget_s, max_age_s=config.effective_max_age_s)


@dataclass(frozen=True, slots=True)
class Decoded:
    """One decoded track: a measurement, or the reason it was rejected.

    ``raw`` is the track's JSON object as received when the payload parsed and the track
    is an object (even if rejected), else ``None`` (also for a batch refused as a whole).
    """

    measurement: Measurement | None
    reason: str | None
    raw: dict[str, Any] | None

    @property
    def accepted(self) -> bool:
        return self.measurement is not None


_FIELD_SET = frozenset(TRACK_FIELDS)
_REQUIRED = ("schema", "id", "role", "position")
_REQUIRED_SET = frozenset(_REQUIRED)


def _check_header(obj: dict[str, Any]) -> tuple[str, Role]:
    if not _FIELD_SET.issuperset(obj):
        unknown = next(k for k in obj if k not in _FIELD_SET)
        raise Reject(f"unknown field {unknown[:40]!r} (allowed: {', '.join(TRACK_FIELDS)})")
    if not _REQUIRED_SET.issubset(obj):
        missing = next(k for k in _REQUIRED if k not in obj)
        raise Reject(f"missing required field {missing!r}")
    schema = obj["schema"]
    if not isinstance(schema, str):
        raise Reject(f"schema: expected a string, got {json_type(schema)}")
    if schema != SCHEMA_V1:
        raise Reject(f"schema: unknown schema {schema[:40]!r} (this decoder reads "
                      f"{SCHEMA_V1!r})")
    track_id = obj["id"]
    if not isinstance(track_id, str):
        raise Reject(f"id: expected a string, got {json_type(track_id)}")
    if not 1 <= len(track_id) <= ID_MAX_CHARS:
        raise Reject(f"id: expected 1-{ID_MAX_CHARS} characters, got {len(track_id)}")
    role: Role = "goal" if choice(obj["role"], "role", "role", ROLES) == "goal" else "obstacle"
    if obj.get("frame") is not None:
        frame = obj["frame"]
        if not isinstance(frame, str):
            raise Reject(f"frame: expected a string, got {json_type(frame)}")
        if frame not in FRAMES:
            raise Reject(f"frame: unsupported frame {frame[:40]!r} (only 'local_ned' for now)")
    return track_id, role


def _stamp(obj: dict[str, Any], now_s: float, limits: CodecLimits) -> float:
    if obj.get("stamp") is None:
        return now_s
    stamp = number(obj["stamp"], "stamp", B.MIN_STAMP_S, B.MAX_STAMP_S, "s")
    ahead = stamp - now_s
    if ahead > limits.skew_budget_s:
        raise Reject(f"stamp {ahead:.1f} s in the future (skew budget "
                      f"{limits.skew_budget_s} s)")
    if -ahead > limits.max_age_s:
        raise Reject(f"stamp {-ahead:.1f} s in the past (max age {limits.max_age_s} s)")
    return stamp


def _shape(obj: dict[str, Any], limits: CodecLimits) -> Shape:
    shape = obj.get("shape")
    if shape is None:
        return None
    if not isinstance(shape, dict):
        raise Reject(f"shape: expected an object, got {json_type(shape)}")
    if "type" not in shape:
        raise Reject("shape: missing required field 'type'")
    kind = choice(shape["type"], "shape.type", "shape type", ("sphere", "polygon"))
    allowed = ("type", "radius") if kind == "sphere" else ("type", "vertices")
    extra = [k for k in shape if k not in allowed]
    if extra:
        raise Reject(f"shape: unknown field {extra[0][:40]!r} for a {kind} "
                      f"(allowed: {', '.join(allowed)})")
    if kind == "sphere":
        if "radius" not in shape:
            raise Reject("shape: missing required field 'radius'")
        return ("sphere", number(shape["radius"], "shape.radius", 0.0, B.MAX_RADIUS_M, "m"))
    return ("polygon", _polygon(shape.get("vertices"), limits))


def _polygon(value: Any, limits: CodecLimits) -> FloatArray:
    where = "shape.vertices"
    if value is None:
        raise Reject("shape: missing required field 'vertices'")
    if not isinstance(value, list):
        raise Reject(f"{where}: expected a list of [x, y] pairs, got {json_type(value)}")
    if not 3 <= len(value) <= limits.max_vertices:
        raise Reject(f"{where}: expected 3-{limits.max_vertices} vertices, got {len(value)}")
    vertices = np.stack([vector(v, f"{where}[{i}]", 2, B.MAX_ABS_VERTEX_M, "m")
                         for i, v in enumerate(value)])
    problem = polygon_problem(vertices)
    if problem is not None:
        raise Reject(f"{where}: {problem}")
    return vertices


def _track(obj: Any, now_s: float, limits: CodecLimits, source_key: str | None) -> Measurement:
    if not isinstance(obj, dict):
        raise Reject(f"expected a JSON object, got {json_type(obj)}")
    track_id, role = _check_header(obj)
    pos = vector(obj["position"], "position", 3, *VECTOR_BOUNDS["position"])
    vel = optional_vector(obj, "velocity")
    acc = optional_vector(obj, "acceleration")
    pos_std = optional_std(obj, "position_std")
    vel_std = optional_std(obj, "velocity_std")
    shape = _shape(obj, limits)
    stamp = _stamp(obj, now_s, limits)
    return Measurement(track_id=track_id, role=role, stamp_s=stamp, pos_ned_m=pos,
                       vel_ned_m_s=vel, acc_ned_m_s2=acc, pos_std_m=pos_std,
                       vel_std_m_s=vel_std, shape=shape, source_key=source_key)


def _one(obj: Any, now_s: float, limits: CodecLimits, source_key: str | None,
         prefix: str = "") -> Decoded:
    raw = obj if isinstance(obj, dict) else None
    try:
        return Decoded(_track(obj, now_s, limits, source_key), None, raw)
    except Reject as exc:
        return Decoded(None, f"{prefix}{exc}", raw)


def decode(payload: bytes, now_s: float, limits: CodecLimits = CodecLimits(),
           source_key: str | None = None) -> list[Decoded]:
    """Decode one Zenoh sample into one :class:`Decoded` per track.

    Parameters
    ----------
    payload : bytes
        The sample's payload.
    now_s : float
        Receive time, UNIX epoch seconds: the stamp of tracks without one, and the
        reference for the skew budget and maximum age.
    limits : CodecLimits
    source_key : str, optional
        The key expression the sample arrived on, copied into each measurement.

    Returns
    -------
    list of Decoded
        Never empty. A batch element that fails is reported as ``tracks[i]: <reason>``.
        Never raises: a failure nothing above foresaw (a bug) is logged and reported as
        ``decoder error: ...`` (the fuzz tests assert it never happens).
    """
    try:
        return _decode(payload, now_s, limits, source_key)
    except Exception as exc:  # the codec is total: the loop must never see a raise
        log.exception("track decoder error")
        return [Decoded(None, f"decoder error: {type(exc).__name__}", None)]


def _decode(payload: bytes, now_s: float, limits: CodecLimits,
            source_key: str | None) -> list[Decoded]:
    if not math.isfinite(now_s):
        return [Decoded(None, f"receive time {now_s} is not finite", None)]
    try:
        obj = loads_strict(payload, limits.max_payload_bytes, limits.max_depth)
    except StrictJsonError as exc:
        return [Decoded(None, str(exc), None)]
    if not (isinstance(obj, dict) and "tracks" in obj):
        return [_one(obj, now_s, limits, source_key)]
    extra = [k for k in obj if k != "tracks"]
    if extra:
        return [Decoded(None, f"unknown field {extra[0][:40]!r} in a batch (a batch holds "
                        "only 'tracks')", None)]
    tracks = obj["tracks"]
    if not isinstance(tracks, list) or not tracks:
        got = "an empty list" if tracks == [] else json_type(tracks)
        return [Decoded(None, f"tracks: expected a non-empty list of track objects, got {got}",
                        None)]
    if len(tracks) > limits.max_batch:
        return [Decoded(None, f"tracks: batch of {len(tracks)} tracks exceeds the limit of "
                        f"{limits.max_batch}", None)]
    return [_one(t, now_s, limits, source_key, f"tracks[{i}]: ") for i, t in enumerate(tracks)]


# -------------------------------------------------------------------- encode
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
    try:
        _track(obj, obj.get("stamp", 0.0), CodecLimits(), None)
    except Reject as exc:
        raise ValueError(str(exc)) from None
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def encode_batch(tracks: Sequence[dict[str, Any]]) -> bytes:
    """Encode ``{"tracks": [...]}`` from objects made by :func:`track_object`."""
    return json.dumps({"tracks": list(tracks)}, separators=(",", ":"),
                      allow_nan=False).encode()


def measurement_to_json(m: Measurement) -> dict[str, Any]:
    """A decoded measurement back as a v1 JSON object (what ``tracks echo`` prints)."""
    shape: dict[str, Any] | None = None
    if m.shape is not None and m.shape[0] == "sphere":
        shape = {"type": "sphere", "radius": float(m.shape[1])}
    elif m.shape is not None:
        shape = {"type": "polygon", "vertices": np.asarray(m.shape[1]).tolist()}
    return track_object(m.track_id, m.role, m.pos_ned_m, m.vel_ned_m_s, m.acc_ned_m_s2,
                        m.stamp_s, m.pos_std_m, m.vel_std_m_s, shape)
