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


class _Reject(ValueError):
    """Internal: the reason a payload or track is rejected."""


# ------------------------------------------------------------ field checking
def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int | float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    return "object" if isinstance(value, dict) else type(value).__name__


def _number(value: Any, where: str, lo: float, hi: float, unit: str) -> float:
    """A JSON number in [lo, hi] as a float, else a reason naming ``where`` and the range."""
    if type(value) is float and lo <= value <= hi:  # the usual case (inf fails the range)
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Reject(f"{where}: expected a number, got {_json_type(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise _Reject(f"{where}: number too large") from None
    if not math.isfinite(number):
        raise _Reject(f"{where}: number {number} is not finite")
    if not lo <= number <= hi:
        raise _Reject(f"{where}: {number:g} {unit} is outside [{lo:g}, {hi:g}] {unit}")
    return number


def _vector(value: Any, where: str, length: int, bound: float, unit: str) -> FloatArray:
    # fast path: the usual list of floats in range (inf fails the range test, and a JSON
    # parser never produces NaN); anything else takes the element-wise path for a reason
    if (type(value) is list and len(value) == length
            and all(type(v) is float for v in value)
            and -bound <= min(value) and max(value) <= bound):
        return np.array(value)
    if not isinstance(value, list):
        raise _Reject(f"{where}: expected a list of {length} numbers, got {_json_type(value)}")
    if len(value) != length:
        raise _Reject(f"{where}: expected {length} numbers, got {len(value)}")
    return np.array([_number(v, f"{where}[{i}]", -bound, bound, unit)
                     for i, v in enumerate(value)])


_VECTOR_BOUNDS = {"position": (B.MAX_ABS_POSITION_M, "m"),
                  "velocity": (B.MAX_ABS_VELOCITY_M_S, "m/s"),
                  "acceleration": (B.MAX_ABS_ACCELERATION_M_S2, "m/s^2")}
_STD_BOUNDS = {"position_std": (B.MAX_POSITION_STD_M, "m"),
               "velocity_std": (B.MAX_VELOCITY_STD_M_S, "m/s")}


def _optional_vector(obj: dict[str, Any], name: str) -> FloatArray | None:
    value = obj.get(name)
    return None if value is None else _vector(value, name, 3, *_VECTOR_BOUNDS[name])


def _optional_std(obj: dict[str, Any], name: str) -> float | None:
    value = obj.get(name)
    if value is None:
        return None
    hi, unit = _STD_BOUNDS[name]
    return _number(value, name, B.MIN_STD, hi, unit)


def _choice(value: Any, where: str, noun: str, choices: Sequence[str]) -> str:
    if not isinstance(value, str):
        raise _Reject(f"{where}: expected a string, got {_json_type(value)}")
    if value not in choices:
        allowed = " or ".join(repr(c) for c in choices)
        raise _Reject(f"{where}: unknown {noun} {value[:40]!r} (expected {allowed})")
    return value


_FIELD_SET = frozenset(TRACK_FIELDS)
_REQUIRED = ("schema", "id", "role", "position")
_REQUIRED_SET = frozenset(_REQUIRED)


def _check_header(obj: dict[str, Any]) -> tuple[str, Role]:
    if not _FIELD_SET.issuperset(obj):
        unknown = next(k for k in obj if k not in _FIELD_SET)
        raise _Reject(f"unknown field {unknown[:40]!r} (allowed: {', '.join(TRACK_FIELDS)})")
    if not _REQUIRED_SET.issubset(obj):
        missing = next(k for k in _REQUIRED if k not in obj)
        raise _Reject(f"missing required field {missing!r}")
    schema = obj["schema"]
    if not isinstance(schema, str):
        raise _Reject(f"schema: expected a string, got {_json_type(schema)}")
    if schema != SCHEMA_V1:
        raise _Reject(f"schema: unknown schema {schema[:40]!r} (this decoder reads "
                      f"{SCHEMA_V1!r})")
    track_id = obj["id"]
    if not isinstance(track_id, str):
        raise _Reject(f"id: expected a string, got {_json_type(track_id)}")
    if not 1 <= len(track_id) <= ID_MAX_CHARS:
        raise _Reject(f"id: expected 1-{ID_MAX_CHARS} characters, got {len(track_id)}")
    role: Role = "goal" if _choice(obj["role"], "role", "role", ROLES) == "goal" else "obstacle"
    if obj.get("frame") is not None:
        frame = obj["frame"]
        if not isinstance(frame, str):
            raise _Reject(f"frame: expected a string, got {_json_type(frame)}")
        if frame not in FRAMES:
            raise _Reject(f"frame: unsupported frame {frame[:40]!r} (only 'local_ned' for now)")
    return track_id, role


def _stamp(obj: dict[str, Any], now_s: float, limits: CodecLimits) -> float:
    if obj.get("stamp") is None:
        return now_s
    stamp = _number(obj["stamp"], "stamp", B.MIN_STAMP_S, B.MAX_STAMP_S, "s")
    ahead = stamp - now_s
    if ahead > limits.skew_budget_s:
        raise _Reject(f"stamp {ahead:.1f} s in the future (skew budget "
                      f"{limits.skew_budget_s} s)")
    if -ahead > limits.max_age_s:
        raise _Reject(f"stamp {-ahead:.1f} s in the past (max age {limits.max_age_s} s)")
    return stamp


def _shape(obj: dict[str, Any], limits: CodecLimits) -> Shape:
    shape = obj.get("shape")
    if shape is None:
        return None
    if not isinstance(shape, dict):
        raise _Reject(f"shape: expected an object, got {_json_type(shape)}")
    if "type" not in shape:
        raise _Reject("shape: missing required field 'type'")
    kind = _choice(shape["type"], "shape.type", "shape type", ("sphere", "polygon"))
    allowed = ("type", "radius") if kind == "sphere" else ("type", "vertices")
    extra = [k for k in shape if k not in allowed]
    if extra:
        raise _Reject(f"shape: unknown field {extra[0][:40]!r} for a {kind} "
                      f"(allowed: {', '.join(allowed)})")
    if kind == "sphere":
        if "radius" not in shape:
            raise _Reject("shape: missing required field 'radius'")
        return ("sphere", _number(shape["radius"], "shape.radius", 0.0, B.MAX_RADIUS_M, "m"))
    return ("polygon", _polygon(shape.get("vertices"), limits))


def _polygon(value: Any, limits: CodecLimits) -> FloatArray:
    where = "shape.vertices"
    if value is None:
        raise _Reject("shape: missing required field 'vertices'")
    if not isinstance(value, list):
        raise _Reject(f"{where}: expected a list of [x, y] pairs, got {_json_type(value)}")
    if not 3 <= len(value) <= limits.max_vertices:
        raise _Reject(f"{where}: expected 3-{limits.max_vertices} vertices, got {len(value)}")
    vertices = np.stack([_vector(v, f"{where}[{i}]", 2, B.MAX_ABS_VERTEX_M, "m")
                         for i, v in enumerate(value)])
    problem = polygon_problem(vertices)
    if problem is not None:
        raise _Reject(f"{where}: {problem}")
    return vertices


def _track(obj: Any, now_s: float, limits: CodecLimits, source_key: str | None) -> Measurement:
    if not isinstance(obj, dict):
        raise _Reject(f"expected a JSON object, got {_json_type(obj)}")
    track_id, role = _check_header(obj)
    pos = _vector(obj["position"], "position", 3, *_VECTOR_BOUNDS["position"])
    vel = _optional_vector(obj, "velocity")
    acc = _optional_vector(obj, "acceleration")
    pos_std = _optional_std(obj, "position_std")
    vel_std = _optional_std(obj, "velocity_std")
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
    except _Reject as exc:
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
        got = "an empty list" if tracks == [] else _json_type(tracks)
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
    except _Reject as exc:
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
