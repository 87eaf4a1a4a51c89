"""Track message codec (v1 and v2): strict JSON decoding with a precise reason for every
rejection.

The wire format (``../shared/DESIGN.md``, schemas ``apf_mav/schemas/track-v1.json`` and
``track-v2.json``) is a UTF-8 JSON object, one track per Zenoh sample, or a batch
``{"tracks": [...]}``. Version 2 (``apf-mav/track/2``) adds ``"frame": "global"``: WGS84
``position = [lat, lon, alt]`` with an ``altitude_ref`` (:mod:`apf_mav.io.globaltrack`),
converted to local NED with the receiver's :class:`~apf_mav.estimation.geodetic.GeoFrame`;
everything else is v1's, and v1 messages are read unchanged.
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
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.estimation import bounds as B
from apf_mav.estimation.config import EstimationConfig
from apf_mav.estimation.geodetic import GeoFrame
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
from apf_mav.io.globaltrack import Held, geodetic_position, to_local
from apf_mav.io.shapes import is_convex, polygon_problem
from apf_mav.io.strictjson import StrictJsonError, loads_strict

log = logging.getLogger(__name__)
# the encoders are in apf_mav.io.encode (which checks what it builds with check_track)
__all__ = ["CodecLimits", "Decoded", "check_track", "decode", "decode_object", "is_convex",
           "polygon_problem"]

SCHEMA_V1 = "apf-mav/track/1"
SCHEMA_V2 = "apf-mav/track/2"
SCHEMAS = (SCHEMA_V1, SCHEMA_V2)
FRAMES = ("local_ned", "global")
ROLES = ("goal", "obstacle")
TRACK_FIELDS = ("schema", "id", "role", "stamp", "frame", "position", "velocity",
                "acceleration", "position_std", "velocity_std", "shape")
TRACK_FIELDS_V2 = (*TRACK_FIELDS, "altitude_ref")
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
    ``held``: the track is valid but global, and the receiver has no origin (or no home
    altitude for ``relative_home``) yet: ``reason`` says which.
    """

    measurement: Measurement | None
    reason: str | None
    raw: dict[str, Any] | None
    held: bool = False  # a valid global track the receiver cannot place yet (no origin)

    @property
    def accepted(self) -> bool:
        return self.measurement is not None


_FIELD_SET = frozenset(TRACK_FIELDS)
_FIELD_SET_V2 = frozenset(TRACK_FIELDS_V2)
_REQUIRED = ("schema", "id", "role", "position")
_REQUIRED_SET = frozenset(_REQUIRED)


def _check_header(obj: dict[str, Any]) -> tuple[str, Role, bool]:
    """(id, role, is_global) of a track object whose structure is right so far."""
    schema = obj.get("schema")
    v2 = schema == SCHEMA_V2
    fields, names = (_FIELD_SET_V2, TRACK_FIELDS_V2) if v2 else (_FIELD_SET, TRACK_FIELDS)
    if not fields.issuperset(obj):
        unknown = next(k for k in obj if k not in fields)
        raise Reject(f"unknown field {unknown[:40]!r} (allowed: {', '.join(names)})")
    if not _REQUIRED_SET.issubset(obj):
        missing = next(k for k in _REQUIRED if k not in obj)
        raise Reject(f"missing required field {missing!r}")
    if not isinstance(schema, str):
        raise Reject(f"schema: expected a string, got {json_type(schema)}")
    if schema not in SCHEMAS:
        raise Reject(f"schema: unknown schema {schema[:40]!r} (this decoder reads "
                      f"{SCHEMA_V1!r} and {SCHEMA_V2!r})")
    track_id = obj["id"]
    if not isinstance(track_id, str):
        raise Reject(f"id: expected a string, got {json_type(track_id)}")
    if not 1 <= len(track_id) <= ID_MAX_CHARS:
        raise Reject(f"id: expected 1-{ID_MAX_CHARS} characters, got {len(track_id)}")
    role: Role = "goal" if choice(obj["role"], "role", "role", ROLES) == "goal" else "obstacle"
    frame = obj.get("frame")
    if frame is not None:
        if not isinstance(frame, str):
            raise Reject(f"frame: expected a string, got {json_type(frame)}")
        if frame not in FRAMES:
            raise Reject(f"frame: unsupported frame {frame[:40]!r} (expected 'local_ned' or "
                          "'global')")
        if frame == "global" and not v2:
            raise Reject(f"frame: 'global' needs schema {SCHEMA_V2!r} (this message says "
                          f"{SCHEMA_V1!r})")
    if frame != "global" and obj.get("altitude_ref") is not None:
        raise Reject("altitude_ref: only for frame 'global'")
    return track_id, role, frame == "global"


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


def _track(obj: Any, now_s: float, limits: CodecLimits, source_key: str | None,
           geo: GeoFrame | None = None) -> Measurement:
    if not isinstance(obj, dict):
        raise Reject(f"expected a JSON object, got {json_type(obj)}")
    fast = _common_track(obj, now_s, limits, source_key)
    if fast is not None:
        return fast
    track_id, role, is_global = _check_header(obj)
    fix = geodetic_position(obj) if is_global else None
    pos = None if is_global else vector(obj["position"], "position", 3,
                                        *VECTOR_BOUNDS["position"])
    vel = optional_vector(obj, "velocity")
    acc = optional_vector(obj, "acceleration")
    pos_std = optional_std(obj, "position_std")
    vel_std = optional_std(obj, "velocity_std")
    shape = _shape(obj, limits)
    stamp = _stamp(obj, now_s, limits)
    if fix is not None:  # every field checked: now place it (or hold it back)
        pos, vel, acc = to_local(geo, fix, vel, acc)
    if pos is None:
        raise Reject("position: missing")  # unreachable: one of the branches set it
    return Measurement(track_id=track_id, role=role, stamp_s=stamp, pos_ned_m=pos,
                       vel_ned_m_s=vel, acc_ned_m_s2=acc, pos_std_m=pos_std,
                       vel_std_m_s=vel_std, shape=shape, source_key=source_key,
                       from_global=fix is not None)


_POS_B, _VEL_B, _ACC_B = (VECTOR_BOUNDS[k][0] for k in ("position", "velocity", "acceleration"))


def _vec3(value: Any, bound: float) -> bool:
    """True for the usual list of three floats within ``bound`` (NaN and inf fail)."""
    if type(value) is not list or len(value) != 3:
        return False
    a, b, c = value
    return (type(a) is float and type(b) is float and type(c) is float
            and -bound <= a <= bound and -bound <= b <= bound and -bound <= c <= bound)


def _common_track(obj: dict[str, Any], now_s: float, limits: CodecLimits,
                  source_key: str | None) -> Measurement | None:
    """The well-formed common track (a point or a sphere, float fields in range) in one
    pass, or None: then the field-by-field path decides, with its reason. Accepts exactly
    what that path accepts, with the same values (the tests compare the two)."""
    if not _FIELD_SET.issuperset(obj):
        return None
    get = obj.get
    track_id, role, pos = get("id"), get("role"), get("position")
    if (get("schema") != SCHEMA_V1 or type(track_id) is not str
            or not 1 <= len(track_id) <= ID_MAX_CHARS or role not in ROLES
            or get("frame", "local_ned") not in _FRAMES_OR_NONE or not _vec3(pos, _POS_B)):
        return None
    vel, acc, pstd, vstd = get("velocity"), get("acceleration"), get("position_std"), \
        get("velocity_std")
    if not ((vel is None or _vec3(vel, _VEL_B)) and (acc is None or _vec3(acc, _ACC_B))
            and (pstd is None or (type(pstd) is float and B.MIN_STD <= pstd
                                  <= B.MAX_POSITION_STD_M))
            and (vstd is None or (type(vstd) is float and B.MIN_STD <= vstd
                                  <= B.MAX_VELOCITY_STD_M_S))):
        return None
    shape: Shape = None
    sh = get("shape")
    if sh is not None:
        if (type(sh) is not dict or len(sh) != 2 or sh.get("type") != "sphere"
                or type(r := sh.get("radius")) is not float or not 0.0 <= r <= B.MAX_RADIUS_M):
            return None
        shape = ("sphere", r)
    stamp = get("stamp")
    if stamp is None:
        stamp = now_s
    elif (type(stamp) is not float or not B.MIN_STAMP_S <= stamp <= B.MAX_STAMP_S
          or not -limits.max_age_s <= stamp - now_s <= limits.skew_budget_s):
        return None
    return Measurement(track_id=track_id, role="goal" if role == "goal" else "obstacle",
                       stamp_s=stamp, pos_ned_m=np.array(pos),
                       vel_ned_m_s=None if vel is None else np.array(vel),
                       acc_ned_m_s2=None if acc is None else np.array(acc), pos_std_m=pstd,
                       vel_std_m_s=vstd, shape=shape, source_key=source_key)


_FRAMES_OR_NONE = ("local_ned", None)  # the fast path's frames: v1 knows no other


def _one(obj: Any, now_s: float, limits: CodecLimits, source_key: str | None,
         prefix: str = "", geo: GeoFrame | None = None) -> Decoded:
    raw = obj if isinstance(obj, dict) else None
    try:
        return Decoded(_track(obj, now_s, limits, source_key, geo), None, raw)
    except Held as exc:
        return Decoded(None, f"{prefix}{exc}", raw, held=True)
    except Reject as exc:
        return Decoded(None, f"{prefix}{exc}", raw)


def decode_object(obj: Any, now_s: float, limits: CodecLimits = CodecLimits(),
                  source_key: str | None = None, geo: GeoFrame | None = None) -> Decoded:
    """Judge one track object exactly as :func:`decode` judges a payload holding it: it is
    written as JSON and decoded, so a NaN or infinity in it meets the strict parser (the
    ROS 2 bridge's messages take this path, as bytes). Never raises."""
    try:
        payload = json.dumps(obj, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        return Decoded(None, f"not a JSON track object: {exc}", None)
    out = decode(payload, now_s, limits, source_key, geo)
    return out[0] if len(out) == 1 else Decoded(None, "expected one track, got a batch", None)


def decode(payload: bytes, now_s: float, limits: CodecLimits = CodecLimits(),
           source_key: str | None = None, geo: GeoFrame | None = None) -> list[Decoded]:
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
    geo : GeoFrame, optional
        The vehicle's local frame (the autopilot's origin) for v2 global tracks; None:
        they are held back (``Decoded.held``).

    Returns
    -------
    list of Decoded
        Never empty. A batch element that fails is reported as ``tracks[i]: <reason>``.
        Never raises: a failure nothing above foresaw (a bug) is logged and reported as
        ``decoder error: ...`` (the fuzz tests assert it never happens).
    """
    try:
        return _decode(payload, now_s, limits, source_key, geo)
    except Exception as exc:  # the codec is total: the loop must never see a raise
        log.exception("track decoder error")
        return [Decoded(None, f"decoder error: {type(exc).__name__}", None)]


def _decode(payload: bytes, now_s: float, limits: CodecLimits,
            source_key: str | None, geo: GeoFrame | None) -> list[Decoded]:
    if not math.isfinite(now_s):
        return [Decoded(None, f"receive time {now_s} is not finite", None)]
    try:
        obj = loads_strict(payload, limits.max_payload_bytes, limits.max_depth)
    except StrictJsonError as exc:
        return [Decoded(None, str(exc), None)]
    if not (isinstance(obj, dict) and "tracks" in obj):
        return [_one(obj, now_s, limits, source_key, "", geo)]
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
    return [_one(t, now_s, limits, source_key, f"tracks[{i}]: ", geo)
            for i, t in enumerate(tracks)]


def check_track(obj: dict[str, Any]) -> str | None:
    """Why the encoders' ``obj`` would not pass :func:`decode` whatever the stamp's age and
    the receiver's origin, or None (a global track only the origin can place is fine)."""
    try:
        _track(obj, obj.get("stamp", 0.0), CodecLimits(), None)
    except Held:
        return None
    except Reject as exc:
        return str(exc)
    return None
