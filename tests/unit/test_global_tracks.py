"""Global (WGS84) tracks: the geodetic conversions, track message v2, the origin re-base."""

from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.estimation import EstimationConfig, TrackTable
from apf_mav.estimation.geodetic import GeoFrame, GeoOrigin, origin_from_home
from apf_mav.io.codec import decode
from apf_mav.io.encode import encode_global_track, encode_track, global_track_object
from apf_mav.paths import schemas_dir

# the module's fixture is built once: its tests on one xdist worker
pytestmark = [pytest.mark.unit, pytest.mark.xdist_group("test_global_tracks")]

NOW = 1_765_713_600.0
ZURICH = GeoOrigin(47.397742, 8.545594, 488.0)
A, E2 = 6_378_137.0, 6.69437999014e-3  # WGS84 semi-major axis, first eccentricity squared


def radii(lat_deg: float) -> tuple[float, float]:
    """WGS84 meridian (M) and prime-vertical (N) radii of curvature at ``lat_deg``."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    return A * (1 - E2) / (1 - E2 * s2) ** 1.5, A / math.sqrt(1 - E2 * s2)


@pytest.fixture(scope="module")
def v2_schema() -> jsonschema.Draft202012Validator:
    schema = json.loads((schemas_dir() / "track-v2.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


# ---------------------------------------------------------------- geodetic
def test_small_offsets_match_the_radii_of_curvature() -> None:
    # 1e-4 deg (11 m) north and east of the origin, 12 m up: first order in the offset
    # on the ellipsoid, n = M dlat, e = N cos(lat) dlon, d = -dh (+ curvature, < 1e-5 m)
    frame = GeoFrame(ZURICH)
    m_r, n_r = radii(ZURICH.lat_deg)
    d = 1e-4
    ned = frame.to_ned(ZURICH.lat_deg + d, ZURICH.lon_deg + d, ZURICH.alt_amsl_m + 12.0,
                       "amsl")
    assert ned[0] == pytest.approx(m_r * math.radians(d), abs=2e-3)
    assert ned[1] == pytest.approx(n_r * math.cos(math.radians(ZURICH.lat_deg))
                                   * math.radians(d), abs=2e-3)
    assert ned[2] == pytest.approx(-12.0, abs=1e-4)


def test_altitude_references() -> None:
    frame = GeoFrame(ZURICH, home_alt_amsl_m=490.0, geoid_height_m=48.0)
    lat, lon = ZURICH.lat_deg, ZURICH.lon_deg
    assert frame.to_ned(lat, lon, 500.0, "amsl")[2] == pytest.approx(-12.0, abs=1e-9)
    # relative to home: home 2 m above the origin, +10 m above home -> 12 m up
    assert frame.to_ned(lat, lon, 10.0, "relative_home")[2] == pytest.approx(-12.0, abs=1e-9)
    # ellipsoidal 548 m with the geoid 48 m above the ellipsoid -> 500 m AMSL
    assert frame.to_ned(lat, lon, 548.0, "ellipsoid")[2] == pytest.approx(-12.0, abs=1e-9)
    bare = GeoFrame(ZURICH)
    with pytest.raises(ValueError, match="needs HOME_POSITION"):
        bare.to_ned(lat, lon, 10.0, "relative_home")
    with pytest.raises(ValueError, match="geoid_height_m"):
        bare.to_ned(lat, lon, 548.0, "ellipsoid")


def test_round_trip_and_rotation() -> None:
    frame = GeoFrame(ZURICH)
    p = np.array([812.5, -2350.0, -40.0])
    back = frame.to_ned(*frame.from_ned(p), "amsl")
    np.testing.assert_allclose(back, p, atol=1e-6)
    np.testing.assert_allclose(frame.rotation_from(ZURICH.lat_deg, ZURICH.lon_deg), np.eye(3),
                               atol=1e-15)
    # 90 deg of longitude east on the equator: the local north is the same, the local
    # east there points along the origin's down... (x_ecef at the origin)
    eq = GeoFrame(GeoOrigin(0.0, 0.0, 0.0))
    r = eq.rotation_from(0.0, 90.0)
    np.testing.assert_allclose(r @ [1, 0, 0], [1, 0, 0], atol=1e-12)   # north stays north
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-12)   # east there = -x ecef
    np.testing.assert_allclose(r @ [0, 0, 1], [0, -1, 0], atol=1e-12)  # down there = -y ecef


def test_origin_from_home_moves_home_back_by_its_local_position() -> None:
    frame = GeoFrame(ZURICH)
    home_local = (120.0, -35.0, -2.0)
    lat, lon, alt = frame.from_ned(np.array(home_local))
    found = origin_from_home(lat, lon, alt, home_local)
    assert found.source == "home_position"
    # exact to the iteration (1e-10 deg is 11 um)
    assert found.lat_deg == pytest.approx(ZURICH.lat_deg, abs=1e-10)
    assert found.lon_deg == pytest.approx(ZURICH.lon_deg, abs=1e-10)
    assert found.alt_amsl_m == pytest.approx(ZURICH.alt_amsl_m, abs=1e-5)
    assert not found.moved_from(ZURICH) and found.moved_from(None)


def test_rebase_is_the_direct_conversion_in_the_new_frame() -> None:
    old, new = GeoFrame(ZURICH), GeoFrame(GeoOrigin(47.4051, 8.5301, 470.0))
    r, t = old.rebase_to(new)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
    for lat, lon, alt in ((47.398, 8.546, 495.0), (47.41, 8.52, 430.0)):
        np.testing.assert_allclose(r @ old.to_ned(lat, lon, alt, "amsl") + t,
                                   new.to_ned(lat, lon, alt, "amsl"), atol=1e-6)
        # a velocity at the point, seen in each frame
        v_there = np.array([3.0, -1.0, 0.5])
        np.testing.assert_allclose(r @ (old.rotation_from(lat, lon) @ v_there),
                                   new.rotation_from(lat, lon) @ v_there, atol=1e-12)


# ---------------------------------------------------------------- message v2
def global_obj(**kw: object) -> dict[str, object]:
    obj = global_track_object("g", "goal", 47.398, 8.546, 495.0, "amsl", velocity=[1, 2, 0],
                              stamp=NOW - 0.1)
    obj.update(kw)
    return obj


def test_global_track_is_placed_with_the_frame() -> None:
    frame = GeoFrame(ZURICH)
    payload = encode_global_track("g", "goal", 47.398, 8.546, 495.0, "amsl",
                                  velocity=[1.0, 2.0, 0.0], stamp=NOW - 0.1)
    (d,) = decode(payload, NOW, geo=frame)
    assert d.accepted and d.measurement is not None and d.measurement.from_global
    m = d.measurement
    np.testing.assert_allclose(m.pos_ned_m, frame.to_ned(47.398, 8.546, 495.0, "amsl"))
    assert m.vel_ned_m_s is not None
    np.testing.assert_allclose(m.vel_ned_m_s,
                               frame.rotation_from(47.398, 8.546) @ [1.0, 2.0, 0.0])
    # a local v1 track is not marked
    (loc,) = decode(encode_track("o", "obstacle", [1, 2, 3], stamp=NOW), NOW, geo=frame)
    assert loc.measurement is not None and not loc.measurement.from_global


def test_global_track_held_back_without_an_origin() -> None:
    (d,) = decode(json.dumps(global_obj()).encode(), NOW)
    assert not d.accepted and d.held and "no local origin yet" in (d.reason or "")
    (h,) = decode(json.dumps(global_obj(altitude_ref="relative_home")).encode(), NOW,
                  geo=GeoFrame(ZURICH))
    assert h.held and "HOME_POSITION" in (h.reason or "")


V2_REASONS = [
    (global_obj(altitude_ref=None), "altitude_ref: required for frame 'global' (one of "
     "ellipsoid, amsl, relative_home)", True),
    (global_obj(altitude_ref="msl"), "altitude_ref: unknown altitude reference 'msl' "
     "(expected 'ellipsoid' or 'amsl' or 'relative_home')", True),
    (global_obj(position=[91.0, 8.5, 0.0]),
     "position[0] (latitude): 91 deg is outside [-90, 90] deg", True),
    (global_obj(position=[47.0, -181.0, 0.0]),
     "position[1] (longitude): -181 deg is outside [-180, 180] deg", True),
    (global_obj(position=[47.0, 8.0, 2e5]),
     "position[2] (altitude): 200000 m is outside [-10000, 100000] m", True),
    (global_obj(position=[47.0, 8.0]), "position: expected 3 numbers [lat, lon, alt], got 2",
     True),
    (global_obj(frame="local_ned"), "altitude_ref: only for frame 'global'", True),
    (global_obj(altitude_ref="ellipsoid"), "altitude_ref 'ellipsoid' needs [geodetic] "
     "geoid_height_m in the companion config (no geoid model is available offline)", False),
    (global_obj(position=[-47.0, -171.0, 0.0]),  # the antipodes: > 1000 km away
     "position: 1.273e+07 m from the local origin along one axis (at most 1e+06 m)", False),
    (global_obj(colour="red"), "unknown field 'colour' (allowed: schema, id, role, stamp, "
     "frame, position, velocity, acceleration, position_std, velocity_std, shape, "
     "altitude_ref)", True),
]


@pytest.mark.parametrize(("obj", "reason", "schema_rejects"), V2_REASONS,
                         ids=[r[1][:40] for r in V2_REASONS])
def test_each_malformed_global_track_gets_its_reason(obj, reason, schema_rejects,
                                                     v2_schema) -> None:
    (d,) = decode(json.dumps(obj).encode(), NOW, geo=GeoFrame(ZURICH))
    assert (d.reason, d.held) == (reason, False)
    assert v2_schema.is_valid(obj) is (not schema_rejects)


def test_v1_and_v2_messages_pass_the_v2_schema(v2_schema) -> None:
    for payload in (encode_track("o", "obstacle", [1, 2, 3], stamp=NOW),
                    encode_global_track("g", "goal", 47.4, 8.5, 10.0, "relative_home")):
        assert v2_schema.is_valid(json.loads(payload))
    with pytest.raises(ValueError, match="latitude"):
        encode_global_track("g", "goal", 95.0, 8.5, 10.0, "amsl")


near = st.fixed_dictionaries({}, optional={
    "frame": st.sampled_from(["global", "local_ned", None, "enu"]),
    "altitude_ref": st.sampled_from(["amsl", "ellipsoid", "relative_home", None, "x"]),
    "position": st.lists(st.floats(-200, 200) | st.integers(-100, 100), min_size=2,
                         max_size=4)})


@settings(max_examples=300, deadline=None)
@given(extra=near, schema=st.sampled_from(["apf-mav/track/1", "apf-mav/track/2"]))
def test_the_codec_never_accepts_what_the_v2_schema_rejects(extra, schema, v2_schema) -> None:
    obj = {"schema": schema, "id": "a", "role": "goal", "position": [1.0, 2.0, 3.0],
           "stamp": NOW, **extra}
    frame = GeoFrame(ZURICH, home_alt_amsl_m=480.0, geoid_height_m=48.0)
    (d,) = decode(json.dumps(obj).encode(), NOW, geo=frame)
    if d.accepted:
        assert v2_schema.is_valid(obj), obj


# ---------------------------------------------------------------- re-base
def _ingest(table: TrackTable, payload: bytes, frame: GeoFrame, t: float, key: str) -> None:
    (d,) = decode(payload, t, geo=frame, source_key=key)
    assert d.measurement is not None, d.reason
    assert table.ingest(d.measurement, t) == (True, None)


def test_origin_change_rebases_global_tracks_and_leaves_local_ones() -> None:
    old = GeoFrame(ZURICH)
    new = GeoFrame(GeoOrigin(47.3990, 8.5480, 480.0))   # an EKF reset: ~200 m away
    table = TrackTable(EstimationConfig(ndim=2))
    lat, lon, alt = 47.3986, 8.5470, 490.0                # a person standing still
    for k in range(5):
        t = NOW + 0.1 * k
        _ingest(table, encode_global_track("p", "obstacle", lat, lon, alt, "amsl",
                                           velocity=[0.0, 0.0, 0.0], stamp=t), old, t, "g")
        _ingest(table, encode_track("q", "obstacle", [10.0, 20.0, -1.0], stamp=t), old, t, "l")
    before = table.snapshot(NOW + 0.4)
    cov_before = table.track_state(("g", "obstacle", "p"))[1].copy()
    r, t_vec = old.rebase_to(new)
    assert table.rebase_global(r, t_vec) == 1 and table.counters["origin_rebases"] == 1
    after = table.snapshot(NOW + 0.4)
    g = list(after.ids).index("p")
    q = list(after.ids).index("q")
    # the global track is where the new frame puts the same WGS84 point (to 1 cm: the
    # filter's estimate after 5 exact samples is that point to well under 1 mm)
    np.testing.assert_allclose(after.pos_ned_m[g, :2],
                               new.to_ned(lat, lon, alt, "amsl")[:2], atol=1e-2)
    np.testing.assert_allclose(after.pos_ned_m[g, 2], (r @ before.pos_ned_m[g] + t_vec)[2])
    np.testing.assert_array_equal(after.pos_ned_m[q], before.pos_ned_m[q])  # local: as is
    np.testing.assert_array_equal(table.track_state(("g", "obstacle", "p"))[1], cov_before)
    # the next global sample, converted with the new origin, meets its track
    t = NOW + 0.5
    _ingest(table, encode_global_track("p", "obstacle", lat, lon, alt, "amsl",
                                       velocity=[0.0, 0.0, 0.0], stamp=t), new, t, "g")
    assert table.counters["rejected_gate"] == 0


def test_without_the_rebase_the_next_sample_would_be_gated() -> None:
    # the counterfactual of the test above: the same 200 m jump, not re-based
    old, new = GeoFrame(ZURICH), GeoFrame(GeoOrigin(47.3990, 8.5480, 480.0))
    table = TrackTable(EstimationConfig(ndim=2))
    for k in range(5):
        t = NOW + 0.1 * k
        _ingest(table, encode_global_track("p", "obstacle", 47.3986, 8.5470, 490.0, "amsl",
                                           stamp=t), old, t, "g")
    (d,) = decode(encode_global_track("p", "obstacle", 47.3986, 8.5470, 490.0, "amsl",
                                      stamp=NOW + 0.5), NOW + 0.5, geo=new, source_key="g")
    assert d.measurement is not None
    assert table.ingest(d.measurement, NOW + 0.5)[0] is False
    assert table.counters["rejected_gate"] == 1


def test_the_intake_holds_back_then_places_then_rebases() -> None:
    from apf_mav.companion.intake import TrackIntake

    intake = TrackIntake(TrackTable(EstimationConfig(ndim=2)), "apf/uav1/goal",
                         "apf/fleet/uav1/state", "apf/fleet/")
    lat, lon, alt = 47.3986, 8.5470, 490.0

    def sample(t: float) -> tuple[str, bytes, float]:
        return ("apf/uav1/goal", encode_global_track("goal", "goal", lat, lon, alt, "amsl",
                                                     stamp=t), t)

    intake.ingest([sample(NOW)])  # no origin yet: held back and counted, not an error
    assert intake.rejected["held"] == 1 and intake.rejected["codec"] == 0
    assert len(intake.table) == 0
    intake.set_frame(ZURICH, 488.0)
    intake.ingest([sample(NOW + 0.1), sample(NOW + 0.2)])
    assert len(intake.table) == 1 and intake.last_goal_s == NOW + 0.2
    moved = GeoOrigin(47.3990, 8.5480, 480.0)
    intake.set_frame(moved, 488.0)       # the EKF reset
    intake.set_frame(moved, 488.0)       # the same origin again: nothing more
    assert intake.table.counters["origin_rebases"] == 1
    view = intake.view(NOW + 0.2, 2)
    assert view.goal_pos_ned_m is not None
    np.testing.assert_allclose(view.goal_pos_ned_m[:2],
                               GeoFrame(moved).to_ned(lat, lon, alt, "amsl")[:2], atol=0.05)
