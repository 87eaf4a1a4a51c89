"""Track message v1 codec: round trips, exact reasons, batches, and schema agreement."""

from __future__ import annotations

import json
from importlib import resources

import jsonschema
import numpy as np
import pytest

from apf_mav.io.codec import CodecLimits, decode, is_convex
from apf_mav.io.encode import encode_batch, encode_track, measurement_to_json, track_object
from apf_mav.paths import config_dir, schemas_dir

# the module's fixture is built once: its tests on one xdist worker
pytestmark = [pytest.mark.unit, pytest.mark.xdist_group("test_codec")]

NOW = 1_800_000_000.0
SQUARE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]


@pytest.fixture(scope="module")
def validator():
    schema = json.loads((schemas_dir() / "track-v1.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def good(**changes):
    obj = {"schema": "apf-mav/track/1", "id": "obs1", "role": "obstacle", "stamp": NOW - 0.1,
           "frame": "local_ned", "position": [1.0, 2.0, -3.0]}
    obj.update(changes)
    return obj


def test_schema_ships_in_the_package():
    text = resources.files("apf_mav").joinpath("schemas/track-v1.json").read_text()
    assert json.loads(text)["title"].startswith("apf-mav track message")


def test_round_trip_with_every_field(validator):
    payload = encode_track("g1", "goal", [1, 2, 3], velocity=[0.5, 0, -0.1],
                           acceleration=[0.1, 0.2, 0.0], stamp=NOW, position_std=0.2,
                           velocity_std=0.1, shape={"type": "sphere", "radius": 0.7})
    validator.validate(json.loads(payload))
    (d,) = decode(payload, NOW, source_key="apf/v1/goal")
    m = d.measurement
    assert d.reason is None and m is not None
    assert (m.track_id, m.role, m.stamp_s, m.source_key) == ("g1", "goal", NOW, "apf/v1/goal")
    np.testing.assert_array_equal(m.pos_ned_m, [1, 2, 3])
    np.testing.assert_array_equal(m.vel_ned_m_s, [0.5, 0, -0.1])
    np.testing.assert_array_equal(m.acc_ned_m_s2, [0.1, 0.2, 0.0])
    assert (m.pos_std_m, m.vel_std_m_s, m.shape) == (0.2, 0.1, ("sphere", 0.7))
    assert json.loads(encode_track(**_kwargs(measurement_to_json(m)))) == json.loads(payload)


def _kwargs(obj):
    obj = dict(obj)
    obj.pop("schema")
    obj.pop("frame")
    return obj


def test_minimal_message_takes_the_receive_time_and_defaults():
    (d,) = decode(json.dumps({"schema": "apf-mav/track/1", "id": "a", "role": "goal",
                              "position": [0, 0, 0]}).encode(), NOW)
    m = d.measurement
    assert m is not None and m.stamp_s == NOW
    assert m.vel_ned_m_s is None and m.pos_std_m is None and m.shape is None


def test_null_optional_fields_mean_absent(validator):
    obj = good(velocity=None, acceleration=None, stamp=None, position_std=None, shape=None,
               frame=None)
    validator.validate(obj)
    (d,) = decode(json.dumps(obj).encode(), NOW)
    assert d.accepted and d.measurement.stamp_s == NOW


def test_polygon_round_trip(validator):
    payload = encode_track("p", "obstacle", [5, 5, 0], shape={"type": "polygon",
                                                              "vertices": SQUARE})
    validator.validate(json.loads(payload))
    (d,) = decode(payload, NOW)
    assert d.measurement.shape[0] == "polygon"
    np.testing.assert_array_equal(d.measurement.shape[1], SQUARE)


def test_batch_gives_one_entry_per_track_and_bad_ones_do_not_spoil_good_ones(validator):
    objs = [track_object(f"o{i}", "obstacle", [i, 0, 0], stamp=NOW) for i in range(3)]
    validator.validate(json.loads(encode_batch(objs)))
    objs[1]["position"] = [1, 2]
    out = decode(encode_batch(objs), NOW)
    assert [d.accepted for d in out] == [True, False, True]
    assert out[1].reason == "tracks[1]: position: expected 3 numbers, got 2"
    assert out[1].raw is objs[1] or out[1].raw == objs[1]


# (message, exact reason, does the JSON Schema alone reject it too?)
REASONS = [
    (good(position=[1, 2]), "position: expected 3 numbers, got 2", True),
    (good(position="here"), "position: expected a list of 3 numbers, got string", True),
    (good(position=[1, True, 3]), "position[1]: expected a number, got boolean", True),
    (good(velocity=[1, "2", 3]), "velocity[1]: expected a number, got string", True),
    (good(acceleration=[0, 0, 0, 0]), "acceleration: expected 3 numbers, got 4", True),
    ({k: v for k, v in good().items() if k != "id"}, "missing required field 'id'", True),
    ({k: v for k, v in good().items() if k != "schema"}, "missing required field 'schema'",
     True),
    (good(schema="apf-mav/track/3"),
     "schema: unknown schema 'apf-mav/track/3' (this decoder reads 'apf-mav/track/1' and "
     "'apf-mav/track/2')", True),
    (good(id=""), "id: expected 1-64 characters, got 0", True),
    (good(id="x" * 65), "id: expected 1-64 characters, got 65", True),
    (good(id=7), "id: expected a string, got number", True),
    (good(role="target"), "role: unknown role 'target' (expected 'goal' or 'obstacle')", True),
    (good(frame="enu"), "frame: unsupported frame 'enu' (expected 'local_ned' or 'global')",
     True),
    (good(frame="global", altitude_ref="amsl"), "unknown field 'altitude_ref' (allowed: "
     "schema, id, role, stamp, frame, position, velocity, acceleration, position_std, "
     "velocity_std, shape)", True),
    (good(frame="global"), "frame: 'global' needs schema 'apf-mav/track/2' (this message "
     "says 'apf-mav/track/1')", True),
    (good(colour="red"), "unknown field 'colour' (allowed: schema, id, role, stamp, frame, "
     "position, velocity, acceleration, position_std, velocity_std, shape)", True),
    (good(position_std=-1.0), "position_std: -1 m is outside [0.001, 10000] m", True),
    (good(velocity_std=0), "velocity_std: 0 m/s is outside [0.001, 1000] m/s", True),
    (good(position_std=1e-200), "position_std: 1e-200 m is outside [0.001, 10000] m", True),
    # issue 12 item 2: every number has a physical range (apf_mav/estimation/bounds.py)
    (good(position=[1e308, 0, 0]), "position[0]: 1e+308 m is outside [-1e+06, 1e+06] m", True),
    (good(velocity=[0, 2000, 0]), "velocity[1]: 2000 m/s is outside [-1000, 1000] m/s", True),
    (good(acceleration=[0, 0, -1e4]),
     "acceleration[2]: -10000 m/s^2 is outside [-1000, 1000] m/s^2", True),
    (good(stamp=-1.0), "stamp: -1 s is outside [0, 1e+10] s", True),
    (good(stamp=1e300), "stamp: 1e+300 s is outside [0, 1e+10] s", True),
    (good(shape={"type": "sphere", "radius": 1e5}),
     "shape.radius: 100000 m is outside [0, 10000] m", True),
    (good(shape={"type": "polygon", "vertices": [[1e200, 0], [0, 1e200], [-1e200, 0]]}),
     "shape.vertices[0][0]: 1e+200 m is outside [-10000, 10000] m", True),
    (good(shape={"type": "polygon", "vertices": [[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]]}),
     "shape.vertices: vertex 1 is collinear with its neighbours", False),
    (good(shape={"type": "polygon", "vertices": [[0, 0], [1, 0], [1, 0], [0, 1]]}),
     "shape.vertices: vertices 1 and 2 are repeated", False),
    (good(shape={"type": "polygon", "vertices": [
        [np.cos(a), np.sin(a)] for a in np.linspace(0, 4 * np.pi, 5, endpoint=False)]}),
     "shape.vertices: polygon is self-intersecting (its boundary winds 2 times)", False),
    (good(stamp="now"), "stamp: expected a number, got string", True),
    (good(stamp=NOW + 3600.0), "stamp 3600.0 s in the future (skew budget 0.5 s)", False),
    (good(stamp=NOW - 86400.0), "stamp 86400.0 s in the past (max age 5.0 s)", False),
    (good(shape={"type": "sphere", "radius": -0.5}),
     "shape.radius: -0.5 m is outside [0, 10000] m", True),
    (good(shape={"type": "box"}),
     "shape.type: unknown shape type 'box' (expected 'sphere' or 'polygon')", True),
    (good(shape={"type": "polygon", "vertices": [[0, 0], [2, 0], [0, 2], [2, 2]]}),
     "shape.vertices: polygon is not convex (it turns the other way at vertex 2)", False),
    (good(shape={"type": "polygon", "vertices": [[0, 0], [1, 0]]}),
     "shape.vertices: expected 3-64 vertices, got 2", True),
    (good(shape={"type": "sphere", "radius": 1, "height": 2}),
     "shape: unknown field 'height' for a sphere (allowed: type, radius)", True),
    ([1, 2, 3], "expected a JSON object, got array", True),
    ({"tracks": []}, "tracks: expected a non-empty list of track objects, got an empty list",
     True),
    ({"tracks": [good()], "source": "radar"},
     "unknown field 'source' in a batch (a batch holds only 'tracks')", True),
]


@pytest.mark.parametrize(("obj", "reason", "schema_rejects"), REASONS,
                         ids=[r[1][:40] for r in REASONS])
def test_each_malformed_message_gets_its_exact_reason(obj, reason, schema_rejects, validator):
    out = decode(json.dumps(obj).encode(), NOW)
    assert [d.reason for d in out] == [reason]
    assert out[0].measurement is None
    # the shipped schema says the same thing wherever a schema can say it
    assert validator.is_valid(obj) is (not schema_rejects)


def test_reasons_are_distinct():
    reasons = [r for _, r, _ in REASONS]
    assert len(set(reasons)) == len(reasons)


@pytest.mark.parametrize(("payload", "reason"), [
    (b'{"schema": "apf-mav/track/1", "position": [NaN, 0, 0]}',
     "invalid JSON: non-finite number NaN (NaN and Infinity are not allowed)"),
    (b'{"position": [-Infinity, 0, 0]}',
     "invalid JSON: non-finite number -Infinity (NaN and Infinity are not allowed)"),
    (b'{"id": "a", "id": "b"}', "invalid JSON: duplicate field 'id'"),
    (b'{"id": "a",', "invalid JSON: Expecting property name enclosed in double quotes at "
     "line 1 column 12"),
    (b"\xff\xfe{}", "payload is not valid UTF-8 (byte 0xff at position 0)"),
    (b"", "empty payload"),
    (b"[" * 5000 + b"]" * 5000, "invalid JSON: nested 5000 levels deep (limit 8)"),
    (b'{"a": ' * 9 + b"1" + b"}" * 9, "invalid JSON: nested 9 levels deep (limit 8)"),
    (b"9" * 5000, "invalid JSON: integer literal too long"),
])
def test_unparseable_payloads(payload, reason):
    (d,) = decode(payload, NOW)
    assert (d.measurement, d.reason, d.raw) == (None, reason, None)


def test_payload_size_limit_is_checked_before_parsing():
    payload = json.dumps(good(pad="x" * 70_000)).encode()
    (d,) = decode(payload, NOW)
    assert d.reason == f"payload of {len(payload)} bytes exceeds the limit of 65536 bytes"
    (d,) = decode(json.dumps(good()).encode(), NOW, CodecLimits(max_payload_bytes=50))
    assert d.reason is not None and d.reason.endswith("exceeds the limit of 50 bytes")


def test_batch_length_limit():
    objs = [good(id=f"o{i}") for i in range(5)]
    (d,) = decode(encode_batch(objs), NOW, CodecLimits(max_batch=4))
    assert d.reason == "tracks: batch of 5 tracks exceeds the limit of 4"


def test_number_overflowing_to_infinity_is_rejected():
    payload = json.dumps(good()).replace("[1.0, 2.0, -3.0]", "[1e400, 2.0, -3.0]").encode()
    (d,) = decode(payload, NOW)
    assert d.reason == "position[0]: number inf is not finite"


def test_huge_integer_coordinate_is_rejected_not_raised():
    (d,) = decode(json.dumps(good(position=[10**400, 0, 0])).encode(), NOW)
    assert d.reason == "position[0]: number too large"


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"position": [float("nan"), 0, 0]}, "position"),
    ({"position": [0, 0]}, "position"),
    ({"shape": {"type": "polygon", "vertices": [[0, 0], [2, 0], [0, 2], [2, 2]]}}, "convex"),
    ({"role": "target"}, "role"),
    ({"position_std": -1.0}, "position_std"),
])
def test_encode_refuses_what_decode_would_reject(kwargs, words):
    args = {"id": "a", "role": "goal", "position": [0, 0, 0]} | kwargs
    with pytest.raises(ValueError, match=words):
        encode_track(**args)


@pytest.mark.parametrize(("vertices", "convex"), [
    (SQUARE, True),
    (SQUARE[::-1], True),                               # clockwise
    ([[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]], False),  # a collinear vertex
    ([[0, 0], [2, 0], [0, 2], [2, 2]], False),          # bow tie
    ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], False),  # dented
    ([[0, 0], [1, 0], [2, 0]], False),                  # degenerate, zero area
    ([[0, 0], [1, 0], [1, 0], [0, 1]], False),          # repeated vertex
    ([[np.cos(a), np.sin(a)] for a in np.linspace(0, 4 * np.pi, 10, endpoint=False)], False),
])
def test_is_convex(vertices, convex):
    assert is_convex(np.asarray(vertices, float)) is convex


def test_docs_show_the_shipped_schema_and_the_secure_example():
    root = schemas_dir().parents[1]
    doc = (root / "docs" / "tracks.md").read_text()
    assert (schemas_dir() / "track-v1.json").read_text().strip() in doc
    example = (config_dir() / "zenoh-secure-example.toml").read_text()
    assert example[example.index("\n[zenoh]\n"):].strip() in doc


def test_limits_follow_the_estimation_config():
    from apf_mav.estimation import EstimationConfig

    limits = CodecLimits.for_estimation(EstimationConfig(skew_budget_s=0.2, max_age_s=1.0))
    assert (limits.skew_budget_s, limits.max_age_s) == (0.2, 1.0)
    (d,) = decode(json.dumps(good(stamp=NOW - 1.5)).encode(), NOW, limits)
    assert d.reason == "stamp 1.5 s in the past (max age 1.0 s)"


def test_schema_ranges_are_the_bounds_module():
    """The JSON Schema's numbers and apf_mav.estimation.bounds say the same thing."""
    from apf_mav.estimation import bounds as b

    d = json.loads((schemas_dir() / "track-v1.json").read_text())["$defs"]
    assert d["position"]["items"]["maximum"] == -d["position"]["items"]["minimum"] \
        == b.MAX_ABS_POSITION_M
    assert d["velocity"]["items"]["maximum"] == b.MAX_ABS_VELOCITY_M_S
    assert d["acceleration"]["items"]["maximum"] == b.MAX_ABS_ACCELERATION_M_S2
    assert (d["position_std"]["minimum"], d["position_std"]["maximum"]) == \
        (b.MIN_STD, b.MAX_POSITION_STD_M)
    assert (d["velocity_std"]["minimum"], d["velocity_std"]["maximum"]) == \
        (b.MIN_STD, b.MAX_VELOCITY_STD_M_S)
    assert d["sphere"]["properties"]["radius"]["maximum"] == b.MAX_RADIUS_M
    vertex = d["polygon"]["properties"]["vertices"]["items"]["items"]
    assert vertex["maximum"] == -vertex["minimum"] == b.MAX_ABS_VERTEX_M
    stamp = d["track"]["properties"]["stamp"]
    assert (stamp["minimum"], stamp["maximum"]) == (b.MIN_STAMP_S, b.MAX_STAMP_S)


def test_values_at_the_bounds_are_accepted(validator):
    from apf_mav.estimation import bounds as b

    obj = good(position=[b.MAX_ABS_POSITION_M, -b.MAX_ABS_POSITION_M, 0.0],
               velocity=[b.MAX_ABS_VELOCITY_M_S, 0, 0],
               acceleration=[0, 0, -b.MAX_ABS_ACCELERATION_M_S2], position_std=b.MIN_STD,
               velocity_std=b.MAX_VELOCITY_STD_M_S,
               shape={"type": "polygon", "vertices": [[-b.MAX_ABS_VERTEX_M, 0.0],
                                                      [b.MAX_ABS_VERTEX_M, 0.0],
                                                      [0.0, b.MAX_ABS_VERTEX_M]]})
    validator.validate(obj)
    (d,) = decode(json.dumps(obj).encode(), NOW)
    assert d.accepted, d.reason


def test_a_non_finite_receive_time_is_a_reason_not_a_raise():
    (d,) = decode(json.dumps(good()).encode(), float("nan"))
    assert d.reason == "receive time nan is not finite"


def test_nesting_depth_counts_brackets_outside_strings_only():
    from apf_mav.io.strictjson import nesting_depth

    assert nesting_depth(b"") == 0
    assert nesting_depth(b'{"a": [[1], [2, [3]]]}') == 4
    assert nesting_depth(b'{"id": "[[[[{{{{"}') == 1
    assert nesting_depth(b'{"id": "\\\\", "p": [[1]]}') == 3   # an escaped backslash
    assert nesting_depth(b'{"id": "\\\\\\"[[[["}') == 1        # an escaped quote
    # a polygon batch, the deepest valid message, passes the default limit
    objs = [track_object("p", "obstacle", [0, 0, 0], shape={"type": "polygon",
                                                             "vertices": SQUARE})]
    assert nesting_depth(encode_batch(objs)) == 6
    assert decode(encode_batch(objs), NOW)[0].accepted
