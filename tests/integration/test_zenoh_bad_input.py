"""Malformed tracks over real Zenoh: each rejected with its own reason, none reaching a
filter, the counters exact, and the subscriber alive and accepting valid tracks after.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Iterator

import pytest

from apf_mav.estimation import COUNTER_NAMES, EstimationConfig, TrackTable
from apf_mav.io.codec import decode
from apf_mav.io.encode import encode_track
from apf_mav.io.zenoh_io import (
    TrackPublisher,
    TrackSubscriber,
    key_obstacle,
    key_obstacles,
    loopback_settings,
    open_session,
)

pytestmark = pytest.mark.integration


def good(**changes: object) -> dict[str, object]:
    obj: dict[str, object] = {"schema": "apf-mav/track/1", "id": "bad", "role": "obstacle",
                              "stamp": time.time(), "frame": "local_ned",
                              "position": [1.0, 2.0, 0.0]}
    obj.update(changes)
    return {k: v for k, v in obj.items() if v is not _DROP}


_DROP = object()


def j(**changes: object) -> Callable[[], bytes]:
    return lambda: json.dumps(good(**changes)).encode()


def future_stamp(ahead_s: float) -> Callable[[], bytes]:
    """A track stamped ``ahead_s`` after the moment it is built (not after import)."""
    return lambda: json.dumps(good(stamp=time.time() + ahead_s)).encode()


def raw(payload: bytes) -> Callable[[], bytes]:
    return lambda: payload


SQUARE = [[-1, -1], [1, -1], [1, 1], [-1, 1]]
BOW_TIE = [[0, 0], [2, 0], [0, 2], [2, 2]]

# (case, payload builder (built just before sending, so stamps are fresh), reason regex)
CASES: list[tuple[str, Callable[[], bytes], str]] = [
    ("broken JSON", raw(b'{"schema": "apf-mav/track/1", "id": "a",'),
     r"invalid JSON: Expecting property name enclosed in double quotes at line 1 column 41"),
    ("not UTF-8", raw(b'{"id": "\xff"}'),
     r"payload is not valid UTF-8 \(byte 0xff at position 8\)"),
    ("empty payload", raw(b"   "), r"empty payload"),
    ("NaN literal", raw(b'{"position": [NaN, 0, 0]}'),
     r"invalid JSON: non-finite number NaN \(NaN and Infinity are not allowed\)"),
    ("Infinity literal", raw(b'{"position": [0, Infinity, 0]}'),
     r"invalid JSON: non-finite number Infinity \(NaN and Infinity are not allowed\)"),
    ("overflow to infinity",
     lambda: json.dumps(good()).replace("0.0]", "-1e999]").encode(),
     r"position\[2\]: number -inf is not finite"),
    ("coordinate beyond the physical range", j(position=[1e308, 0.0, 0.0]),
     r"position\[0\]: 1e\+308 m is outside \[-1e\+06, 1e\+06\] m"),
    ("polygon vertices at 1e200", j(shape={"type": "polygon",
                                          "vertices": [[1e200, 0], [0, 1e200], [-1e200, 0]]}),
     r"shape.vertices\[0\]\[0\]: 1e\+200 m is outside \[-10000, 10000\] m"),
    ("duplicate key", raw(b'{"id": "a", "role": "goal", "id": "b"}'),
     r"invalid JSON: duplicate field 'id'"),
    ("nested too deeply", raw(b"[" * 20000 + b"]" * 20000),
     r"invalid JSON: nested 20000 levels deep \(limit 8\)"),
    ("integer of 5000 digits", raw(b"7" * 5000), r"invalid JSON: integer literal too long"),
    ("top level array", raw(b"[1, 2, 3]"), r"expected a JSON object, got array"),
    ("top level number", raw(b"42"), r"expected a JSON object, got number"),
    ("missing schema", j(schema=_DROP), r"missing required field 'schema'"),
    ("unknown schema", j(schema="apf-mav/track/9"),
     r"schema: unknown schema 'apf-mav/track/9' \(this decoder reads 'apf-mav/track/1' and "
     r"'apf-mav/track/2'\)"),
    ("schema not a string", j(schema=1), r"schema: expected a string, got number"),
    ("missing id", j(id=_DROP), r"missing required field 'id'"),
    ("empty id", j(id=""), r"id: expected 1-64 characters, got 0"),
    ("id too long", j(id="x" * 65), r"id: expected 1-64 characters, got 65"),
    ("id not a string", j(id=["a"]), r"id: expected a string, got array"),
    ("unknown role", j(role="target"),
     r"role: unknown role 'target' \(expected 'goal' or 'obstacle'\)"),
    ("missing position", j(position=_DROP), r"missing required field 'position'"),
    ("position of 2", j(position=[1, 2]), r"position: expected 3 numbers, got 2"),
    ("position not a list", j(position={"x": 1}),
     r"position: expected a list of 3 numbers, got object"),
    ("position element string", j(position=[1, "2", 3]),
     r"position\[1\]: expected a number, got string"),
    ("position element boolean", j(position=[1, 2, False]),
     r"position\[2\]: expected a number, got boolean"),
    ("velocity of 4", j(velocity=[0, 0, 0, 0]), r"velocity: expected 3 numbers, got 4"),
    ("acceleration element null", j(acceleration=[0, None, 0]),
     r"acceleration\[1\]: expected a number, got null"),
    ("unknown frame", j(frame="enu"),
     r"frame: unsupported frame 'enu' \(expected 'local_ned' or 'global'\)"),
    ("unknown field", j(colour="red"), r"unknown field 'colour' \(allowed: .*\)"),
    ("negative position_std", j(position_std=-0.1),
     r"position_std: -0.1 m is outside \[0.001, 10000\] m"),
    ("velocity_std a string", j(velocity_std="small"),
     r"velocity_std: expected a number, got string"),
    ("stamp far in the future", future_stamp(3600.0),
     r"stamp 3[56]\d\d\.\d s in the future \(skew budget 0.5 s\)"),
    ("stamp ancient", j(stamp=0.0), r"stamp 1\d{9}\.\d s in the past \(max age 5.0 s\)"),
    ("stamp a string", j(stamp="2026-12-14T12:00:00Z"), r"stamp: expected a number, got string"),
    ("negative radius", j(shape={"type": "sphere", "radius": -1.0}),
     r"shape.radius: -1 m is outside \[0, 10000\] m"),
    ("radius a string", j(shape={"type": "sphere", "radius": "big"}),
     r"shape.radius: expected a number, got string"),
    ("unknown shape type", j(shape={"type": "cylinder", "radius": 1}),
     r"shape.type: unknown shape type 'cylinder' \(expected 'sphere' or 'polygon'\)"),
    ("non-convex polygon", j(shape={"type": "polygon", "vertices": BOW_TIE}),
     r"shape.vertices: polygon is not convex \(it turns the other way at vertex 2\)"),
    ("polygon of 2 vertices", j(shape={"type": "polygon", "vertices": SQUARE[:2]}),
     r"shape.vertices: expected 3-64 vertices, got 2"),
    ("polygon vertex of 3", j(shape={"type": "polygon", "vertices": [[0, 0, 0], *SQUARE]}),
     r"shape.vertices\[0\]: expected 2 numbers, got 3"),
    ("shape not an object", j(shape="sphere"), r"shape: expected an object, got string"),
    ("oversized payload", j(position=[1, 2, 3], id="x", pad="p" * 70_000),
     r"payload of 70\d{3} bytes exceeds the limit of 65536 bytes"),
    ("empty batch", raw(b'{"tracks": []}'),
     r"tracks: expected a non-empty list of track objects, got an empty list"),
    ("batch not a list", raw(b'{"tracks": {"id": "a"}}'),
     r"tracks: expected a non-empty list of track objects, got object"),
    ("batch with extra field", lambda: json.dumps({"tracks": [good()], "radar": 1}).encode(),
     r"unknown field 'radar' in a batch \(a batch holds only 'tracks'\)"),
    ("batch too long", lambda: json.dumps({"tracks": [good(id=f"o{i}") for i in range(300)]})
     .encode(), r"tracks: batch of 300 tracks exceeds the limit of 256"),
    ("batch of one bad track", lambda: json.dumps({"tracks": [good(role=None)]}).encode(),
     r"tracks\[0\]: role: expected a string, got null"),
]


@pytest.fixture
def sessions(zenoh_endpoint: str) -> Iterator[tuple[object, object]]:
    with open_session(loopback_settings(listen=zenoh_endpoint)) as sub_session, \
            open_session(loopback_settings(connect=zenoh_endpoint)) as pub_session:
        yield sub_session, pub_session


def _receive(sub: TrackSubscriber, count: int, timeout_s: float = 30.0):
    got: list[tuple[str, bytes, float]] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        got.extend(sub.drain())
        time.sleep(0.005)
    return got


def test_table_has_at_least_25_distinct_cases():
    assert len(CASES) >= 25
    assert len({name for name, _, _ in CASES}) == len(CASES)


def test_malformed_tracks_over_zenoh_are_each_rejected_with_their_reason(sessions):
    sub_session, pub_session = sessions
    table = TrackTable(EstimationConfig(ndim=2))
    rejected: list[str] = []
    with TrackSubscriber(sub_session, [key_obstacles("apf")], capacity=512) as sub, \
            TrackPublisher(pub_session, key_obstacle("apf", "feed"), block=True) as pub:
        assert pub.wait_matched(20.0)
        for _, build, _ in CASES:
            pub.put(build())
        for i in range(3):  # valid tracks right after the bad ones
            pub.put(encode_track(f"ok{i}", "obstacle", [i, 0, 0], stamp=time.time(),
                                 position_std=0.1))
        samples = _receive(sub, len(CASES) + 3)
        assert len(samples) == len(CASES) + 3
        for (name, _, pattern), (key, payload, recv_s) in zip(CASES, samples[:len(CASES)],
                                                               strict=False):
            out = decode(payload, recv_s, source_key=key)
            assert len(out) == 1, name
            assert out[0].measurement is None, name
            assert re.fullmatch(pattern, out[0].reason or ""), (name, out[0].reason)
            rejected.append(out[0].reason or "")
        for key, payload, recv_s in samples[len(CASES):]:
            (d,) = decode(payload, recv_s, source_key=key)
            assert d.measurement is not None, d.reason
            assert table.ingest(d.measurement, recv_s) == (True, None)
        # still alive: another valid track later is received and accepted
        pub.put(encode_track("ok0", "obstacle", [0.1, 0, 0], stamp=time.time(),
                             position_std=0.1))
        ((key, payload, recv_s),) = _receive(sub, 1)
        (d,) = decode(payload, recv_s, source_key=key)
        assert d.measurement is not None and table.ingest(d.measurement, recv_s)[0]
    assert len(set(rejected)) == len(CASES)  # every reason is its own
    expected = dict.fromkeys(COUNTER_NAMES, 0) | {"accepted": 4, "created": 3, "confirmed": 0}
    assert table.counters == expected  # nothing malformed reached a filter
    assert sorted(e.track_id for e in table.estimates(time.time())) == ["ok0", "ok1", "ok2"]
