"""Fuzz targets for the two parsers that read the network: ``codec.decode`` (tracks) and
``parse_command`` (operator commands). Issue 12 items 2 and 3.

Both must be total: whatever the bytes, they return (never raise), every ``Decoded`` is
exactly one of a measurement or a reason, the decoder never reports its own internal
error, and what is accepted lies inside the physical bounds. Each test is bounded (a few
hundred examples, a few seconds). The long coverage-guided run is
``tests/fuzz/atheris_inputs.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apf_mav.companion.commands import MAX_BYTES, decode_command, parse_command
from apf_mav.companion.engagement import COMMANDS
from apf_mav.estimation import bounds
from apf_mav.io.codec import decode
from apf_mav.io.strictjson import nesting_depth

pytestmark = pytest.mark.property

NOW = 1_800_000_000.0
FUZZ = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# numbers a hostile sender would try: huge, tiny, negative zero, big integers
nasty_numbers = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([1e200, -1e200, 1e308, -1e308, 5e-324, -0.0, 1e6, 1e6 + 1, 1e-3,
                     9.99e-4, 1e10, 1e10 + 1]),
    st.integers(min_value=-(10**30), max_value=10**30),
)
json_leaf = st.none() | st.booleans() | nasty_numbers | st.text(max_size=10)
json_values = st.recursive(
    json_leaf,
    lambda kids: st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=10), kids,
                                                               max_size=5),
    max_leaves=30)


def deep(depth: int, opener: str = "[") -> bytes:
    closer = "]" if opener == "[" else "}"
    inner = '{"a":' if opener == "{" else "["
    if opener == "{":
        return (inner * depth + "1" + closer * depth).encode()
    return (opener * depth + closer * depth).encode()


@st.composite
def hostile_tracks(draw: st.DrawFn) -> dict[str, object]:
    """Valid-looking tracks with hostile numbers, shapes and stamps."""
    vec = st.lists(nasty_numbers, min_size=draw(st.integers(2, 3)), max_size=3)
    n_vertices = draw(st.integers(0, 8))
    shape = draw(st.one_of(
        st.none(),
        st.fixed_dictionaries({"type": st.just("sphere"), "radius": nasty_numbers}),
        st.fixed_dictionaries({"type": st.just("polygon"), "vertices": st.lists(
            st.lists(nasty_numbers, min_size=2, max_size=2), min_size=n_vertices,
            max_size=n_vertices)}),
    ))
    obj: dict[str, object] = {
        "schema": "apf-mav/track/1", "id": draw(st.text(min_size=1, max_size=70)),
        "role": draw(st.sampled_from(["goal", "obstacle", "target"])),
        "position": draw(vec), "stamp": NOW + draw(nasty_numbers),
        "position_std": draw(st.none() | nasty_numbers), "shape": shape,
    }
    if draw(st.booleans()):
        obj["velocity"] = draw(vec)
    if draw(st.booleans()):
        obj["acceleration"] = draw(vec)
    return obj


def assert_total(payload: bytes) -> None:
    out = decode(payload, NOW, source_key="apf/world/obstacles/fuzz")
    assert out
    for d in out:
        assert (d.measurement is None) != (d.reason is None), d
        assert d.reason is None or not d.reason.startswith("decoder error"), d.reason
        m = d.measurement
        if m is not None:
            assert np.isfinite(m.pos_ned_m).all()
            assert np.abs(m.pos_ned_m).max() <= bounds.MAX_ABS_POSITION_M
            assert bounds.MIN_STAMP_S <= m.stamp_s <= bounds.MAX_STAMP_S
            for vec, bound in ((m.vel_ned_m_s, bounds.MAX_ABS_VELOCITY_M_S),
                               (m.acc_ned_m_s2, bounds.MAX_ABS_ACCELERATION_M_S2)):
                assert vec is None or np.abs(vec).max() <= bound
            if m.shape is not None and m.shape[0] == "polygon":
                assert np.abs(m.shape[1]).max() <= bounds.MAX_ABS_VERTEX_M


# ------------------------------------------------------------------ codec.decode
@FUZZ
@given(st.binary(max_size=2048))
def test_decode_is_total_on_bytes(payload: bytes) -> None:
    assert_total(payload)


@FUZZ
@given(json_values)
def test_decode_is_total_on_json(value: object) -> None:
    assert_total(json.dumps(value).encode())


@FUZZ
@given(st.lists(hostile_tracks(), min_size=1, max_size=4), st.booleans())
def test_decode_is_total_on_hostile_tracks(objs: list[dict[str, object]], batch: bool) -> None:
    payload = {"tracks": objs} if batch else objs[0]
    assert_total(json.dumps(payload).encode())


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 20_000), st.sampled_from(["[", "{"]))
def test_decode_refuses_deep_nesting_before_parsing(depth: int, opener: str) -> None:
    payload = deep(depth, opener)
    (d,) = decode(payload, NOW)
    assert d.reason is not None
    if depth > 8 and len(payload) <= 65536:
        assert d.reason.startswith("invalid JSON: nested"), d.reason


@FUZZ
@given(json_values)
def test_nesting_depth_is_the_parsed_depth(value: object) -> None:
    def depth(v: object) -> int:
        if isinstance(v, list):
            return 1 + max((depth(x) for x in v), default=0)
        if isinstance(v, dict):
            return 1 + max((depth(x) for x in v.values()), default=0)
        return 0

    assert nesting_depth(json.dumps(value).encode()) == depth(value)


# ------------------------------------------------------------------ parse_command
def assert_command_total(payload: bytes) -> None:
    parsed = decode_command(payload)
    assert (parsed.command is None) != (parsed.reason is None), parsed
    assert parsed.command is None or parsed.command in COMMANDS
    assert parse_command(payload) == parsed.command


@FUZZ
@given(st.binary(max_size=2 * MAX_BYTES))
def test_parse_command_is_total_on_bytes(payload: bytes) -> None:
    assert_command_total(payload)


@FUZZ
@given(json_values | st.fixed_dictionaries({"command": json_values}))
def test_parse_command_is_total_on_json(value: object) -> None:
    assert_command_total(json.dumps(value).encode())


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 100_000), st.sampled_from(["[", "{"]))
def test_parse_command_refuses_deep_nesting(depth: int, opener: str) -> None:
    """Issue 12 item 3: a deeply nested command raised RecursionError."""
    payload = b'{"command": ' + deep(depth, opener) + b"}"
    assert parse_command(payload) is None
    assert_command_total(payload)


@pytest.mark.parametrize(("payload", "command"), [
    (b'{"command": "engage"}', "engage"), (b"land", "land"), (b"  hold\n", "hold"),
    (b'{"command": "disengage", "note": "x"}', "disengage"),
    (b'{"command": "fly"}', None), (b"{broken", None), (b'["engage"]', None), (b"", None),
    (b'{"cmd": "hold"}', None), (b"\xff\xfe", None), (b'{"command": NaN}', None),
    (b"x" * (MAX_BYTES + 1), None), (b'{"command": "engage", "command": "land"}', None),
])
def test_commands_parse(payload: bytes, command: str | None) -> None:
    assert parse_command(payload) == command
    parsed = decode_command(payload)
    assert (parsed.reason is None) == (command is not None)
