"""The codec's fast paths accept exactly what its strict paths accept, with equal values.

Two fast paths (issue 13 item 6): ``strictjson`` parses a payload without backslashes
with orjson and checks duplicate keys by counting colons; ``codec`` builds the common
track (a point or a sphere, float fields in range) in one pass. Each is compared here with
the path it short-cuts, on payloads drawn near the edges: duplicates (also nested and in
batches), colons inside strings, ints for floats, values just out of range, NaN and
infinity, unknown fields, odd frames and shapes, stale and future stamps.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.io import codec, encode, strictjson
from apf_mav.io.codec import CodecLimits
from apf_mav.io.fields import Reject

pytestmark = pytest.mark.property

NOW = 1_800_000_000.0
LIMITS = CodecLimits()


def reference_loads(data: bytes) -> tuple[bool, Any]:
    """The standard library's strict parse (what loads_strict falls back to)."""
    try:
        text = data.decode("utf-8")
        return True, strictjson._DECODER.decode(text)
    except (ValueError, RecursionError):
        return False, None


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
    st.sampled_from([0.0, -0.0, 1e6, 1e6 + 1, -1e6, 1e3, 1e3 + 1e-9, 1e-3, 1e10, 1.8e9]))
keys = st.sampled_from(["schema", "id", "role", "stamp", "frame", "position", "velocity",
                        "acceleration", "position_std", "velocity_std", "shape", "a:b",
                        "type", "radius", "vertices", "extra", "tracks"])
scalars = st.one_of(st.none(), st.booleans(), numbers,
                    st.sampled_from(["apf-mav/track/1", "goal", "obstacle", "local_ned",
                                     "sphere", "polygon", "x:y", "enu", "é", ""]),
                    st.text(max_size=70))
json_values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.lists(st.tuples(keys, inner), max_size=5)), max_leaves=40)


def render(value: Any) -> str:
    """JSON text; a list of (key, value) pairs is an object written as is (so duplicate
    keys are possible); floats in Python's repr (nan/inf become NaN/Infinity literals)."""
    if isinstance(value, list) and value and all(isinstance(x, tuple) for x in value):
        return "{" + ",".join(f"{json.dumps(k)}:{render(v)}" for k, v in value) + "}"
    if isinstance(value, list):
        return "[" + ",".join(render(v) for v in value) + "]"
    return json.dumps(value, ensure_ascii=False)


@settings(max_examples=1500, deadline=None)
@given(json_values)
def test_strict_fast_parse_agrees_with_the_reference(value: Any) -> None:
    data = render(value).encode()
    got = strictjson._fast(data, LIMITS.max_depth)
    if strictjson.bounds_problem(data, LIMITS.max_payload_bytes, LIMITS.max_depth):
        assert got is strictjson._SLOW, data  # too deep: never the fast path's
        return
    ok, want = reference_loads(data)
    if got is strictjson._SLOW:
        return  # the strict path decides (it is the reference)
    assert ok, data
    assert repr(got) == repr(want), data


finite = st.floats(-2e6, 2e6, allow_nan=False)
maybe_bad = st.one_of(finite, st.integers(-5, 5), st.just(math.nan), st.just(math.inf),
                      st.sampled_from([1e6, -1e6, 1e3, -1e3, 1e-3, 1e4, 1e4 + 1]))


@st.composite
def near_tracks(draw: Any) -> dict[str, Any]:
    obj: dict[str, Any] = {
        "schema": draw(st.sampled_from(["apf-mav/track/1", "apf-mav/track/2", "apf-mav/track/3",
                                        1])),
        "id": draw(st.one_of(st.text(min_size=0, max_size=66), st.integers())),
        "role": draw(st.sampled_from(["goal", "obstacle", "other", None, ["goal"]])),
        "position": draw(st.lists(maybe_bad, min_size=2, max_size=4)),
    }
    for name in ("velocity", "acceleration"):
        if draw(st.booleans()):
            obj[name] = draw(st.one_of(st.none(), st.lists(maybe_bad, min_size=3,
                                                           max_size=3)))
    for name in ("position_std", "velocity_std"):
        if draw(st.booleans()):
            obj[name] = draw(st.one_of(st.none(), maybe_bad, st.just(0.0)))
    if draw(st.booleans()):
        obj["stamp"] = draw(st.one_of(st.none(), st.integers(0, 2 * 10**9),
                                      st.floats(NOW - 6, NOW + 1), maybe_bad))
    if draw(st.booleans()):
        obj["frame"] = draw(st.sampled_from(["local_ned", None, "enu", "global", 3]))
    if draw(st.booleans()):
        obj["shape"] = draw(st.one_of(
            st.none(), st.just({"type": "sphere"}), st.just({"type": "sphere", "radius": 1}),
            st.builds(lambda r: {"type": "sphere", "radius": r}, maybe_bad),
            st.just({"type": "sphere", "radius": 0.5, "x": 1}),
            st.just({"type": "polygon", "vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]}),
            st.just([1.0])))
    if draw(st.integers(0, 9)) == 0:
        obj["extra"] = 1
    return obj


def slow_track(obj: dict[str, Any]) -> tuple[bool, Any]:
    """The field-by-field path (what ``_track`` does when the fast one declines)."""
    try:
        track_id, role, is_global = codec._check_header(obj)
        if is_global:
            return True, None  # placed by the geodetic path (never the fast one's case)
        pos = codec.vector(obj["position"], "position", 3, *codec.VECTOR_BOUNDS["position"])
        vel = codec.optional_vector(obj, "velocity")
        acc = codec.optional_vector(obj, "acceleration")
        pos_std = codec.optional_std(obj, "position_std")
        vel_std = codec.optional_std(obj, "velocity_std")
        shape = codec._shape(obj, LIMITS)
        stamp = codec._stamp(obj, NOW, LIMITS)
    except Reject:
        return False, None
    return True, (track_id, role, stamp, pos, vel, acc, pos_std, vel_std, shape)


@settings(max_examples=3000, deadline=None)
@given(near_tracks())
def test_common_track_fast_path_agrees_with_the_field_checks(obj: dict[str, Any]) -> None:
    got = codec._common_track(obj, NOW, LIMITS, "apf/world/obstacles/x")
    ok, want = slow_track(obj)
    if got is None:
        return  # declined: the field checks decide (with their reason)
    assert ok and want is not None, obj
    track_id, role, stamp, pos, vel, acc, pos_std, vel_std, shape = want
    assert (got.track_id, got.role, got.stamp_s, got.pos_std_m, got.vel_std_m_s) == (
        track_id, role, stamp, pos_std, vel_std)
    assert got.shape == shape and got.source_key == "apf/world/obstacles/x"
    for a, b in ((got.pos_ned_m, pos), (got.vel_ned_m_s, vel), (got.acc_ned_m_s2, acc)):
        assert (a is None) == (b is None)
        if a is not None:
            assert a.dtype == np.float64 and np.array_equal(a, b)


def test_common_well_formed_tracks_take_the_fast_path() -> None:
    """The usual message (as every publisher here writes it) is the fast path's case."""
    payload = encode.encode_track(id="o1", role="obstacle", position=[1.0, 2.0, 3.0],
                                 velocity=[0.5, 0.0, 0.0], stamp=NOW - 0.01,
                                 position_std=0.1, shape={"type": "sphere", "radius": 0.5})
    obj = strictjson._fast(payload, LIMITS.max_depth)
    assert obj is not strictjson._SLOW
    assert codec._common_track(obj, NOW, LIMITS, None) is not None
