"""Codec properties: round trips, never raising, and never accepting what the schema refuses."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.io.codec import decode
from apf_mav.io.encode import encode_track
from apf_mav.paths import schemas_dir

pytestmark = pytest.mark.property

NOW = 1_800_000_000.0
VALIDATOR = jsonschema.Draft202012Validator(
    json.loads((schemas_dir() / "track-v1.json").read_text()))

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
vec3 = st.lists(finite, min_size=3, max_size=3)
# velocity and acceleration have their own physical range (apf_mav/estimation/bounds.py)
rate3 = st.lists(st.floats(min_value=-1e3, max_value=1e3), min_size=3, max_size=3)
std = st.floats(min_value=1e-3, max_value=100.0)
ids = st.text(min_size=1, max_size=64)


@st.composite
def tracks(draw):
    shape = draw(st.one_of(
        st.none(),
        st.builds(lambda r: {"type": "sphere", "radius": r}, st.floats(0.0, 100.0)),
        st.builds(lambda n, r: {"type": "polygon", "vertices": [
            [r * np.cos(2 * np.pi * k / n), r * np.sin(2 * np.pi * k / n)] for k in range(n)]},
            st.integers(3, 64), st.floats(0.01, 100.0)),
    ))
    return {
        "id": draw(ids), "role": draw(st.sampled_from(["goal", "obstacle"])),
        "position": draw(vec3), "velocity": draw(st.none() | rate3),
        "acceleration": draw(st.none() | rate3),
        "stamp": NOW + draw(st.floats(-4.9, 0.49)),
        "position_std": draw(st.none() | std), "velocity_std": draw(st.none() | std),
        "shape": shape,
    }


@settings(max_examples=200, deadline=None)
@given(tracks())
def test_encode_decode_round_trip(fields):
    payload = encode_track(**fields)
    assert VALIDATOR.is_valid(json.loads(payload))
    (d,) = decode(payload, NOW)
    m = d.measurement
    assert m is not None, d.reason
    assert (m.track_id, m.role, m.stamp_s) == (fields["id"], fields["role"], fields["stamp"])
    np.testing.assert_array_equal(m.pos_ned_m, fields["position"])
    for got, want in ((m.vel_ned_m_s, fields["velocity"]),
                      (m.acc_ned_m_s2, fields["acceleration"])):
        assert (got is None) == (want is None)
        if want is not None:
            np.testing.assert_array_equal(got, want)
    assert (m.pos_std_m, m.vel_std_m_s) == (fields["position_std"], fields["velocity_std"])


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_arbitrary_bytes_never_raise(payload):
    out = decode(payload, NOW)
    assert out and all((d.measurement is None) != (d.reason is None) for d in out)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | finite | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=20,
)
keys = st.sampled_from(["schema", "id", "role", "stamp", "frame", "position", "velocity",
                        "acceleration", "position_std", "velocity_std", "shape", "extra"])


@st.composite
def near_tracks(draw):
    """Track-like objects: valid ones with fields dropped, replaced or added at random."""
    obj = {"schema": "apf-mav/track/1", "id": draw(ids), "role": "obstacle",
           "position": draw(vec3), "stamp": NOW}
    for key in draw(st.lists(keys, max_size=3)):
        if draw(st.booleans()):
            obj.pop(key, None)
        else:
            obj[key] = draw(json_values | vec3)
    return obj


@settings(max_examples=400, deadline=None)
@given(near_tracks())
def test_codec_never_accepts_what_the_schema_rejects(obj):
    (d,) = decode(json.dumps(obj).encode(), NOW)
    if d.accepted:
        assert VALIDATOR.is_valid(obj), obj
    else:
        assert d.reason


@settings(max_examples=200, deadline=None)
@given(json_values)
def test_arbitrary_json_never_raises(value):
    out = decode(json.dumps(value).encode(), NOW)
    assert out and all((d.measurement is None) != (d.reason is None) for d in out)
