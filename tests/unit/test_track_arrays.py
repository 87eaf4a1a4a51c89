"""The array track table: snapshot, explicit prune, batched ingest, eviction, clock steps.

Issue 13 item 2 (tracks as arrays), issue 12 items 6 (a full table keeps the obstacle
that matters) and 9 (stale stamps refused at decode), and the wall-clock step.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from apf_mav.core.planner import Obstacles, TargetState
from apf_mav.estimation import (
    OUTCOME_COUNTERS,
    EstimationConfig,
    Measurement,
    TrackTable,
    goal_target,
    newest_goal,
    snapshot_obstacles,
    to_obstacles,
)
from apf_mav.estimation.evict import threat_distance
from apf_mav.io.codec import CodecLimits, decode
from apf_mav.io.encode import encode_track

pytestmark = pytest.mark.unit

T0 = 1_000_000.0
SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def meas(t, pos=(0.0, 0.0, 0.0), track_id="o1", role="obstacle", std=0.1, shape=None,
         source_key="apf/world/obstacles", vel=None):
    return Measurement(track_id, role, T0 + t, np.asarray(pos, float),
                       None if vel is None else np.asarray(vel, float), pos_std_m=std,
                       shape=shape, source_key=source_key)


def _mixed_table(ndim):
    rng = np.random.default_rng(3)
    table = TrackTable(EstimationConfig(ndim=ndim, k_sigma=2.0))
    for k in range(6):
        t = 0.05 * k
        for i in range(12):
            shape = ("polygon", SQUARE * (1 + i % 3)) if i % 4 == 0 else \
                ("sphere", 0.5 + i) if i % 4 == 1 else None
            table.ingest(meas(t + 0.001 * i, rng.normal(i, 0.1, 3), f"o{i}", shape=shape,
                              std=0.05 + 0.01 * i, vel=(1.0, -i, 0.1) if i % 2 else None),
                         T0 + t)
        table.ingest(meas(t, (5.0 + t, 6.0, -1.0), "g", "goal", vel=(1.0, 0, 0),
                          source_key="apf/v1/goal"), T0 + t)
    return table


# ------------------------------------------------------------------ snapshot
@pytest.mark.parametrize("ndim", [2, 3])
def test_snapshot_equals_the_list_api_row_for_row(ndim):
    table = _mixed_table(ndim)
    t = T0 + 0.4
    snap = table.snapshot(t)
    ests = table.estimates(t)
    assert len(snap) == len(ests) == 13
    for i, e in enumerate(ests):
        assert (snap.ids[i], snap.roles[i], snap.status[i], snap.source_keys[i]) == \
            (e.track_id, e.role, e.status, e.source_key)
        np.testing.assert_array_equal(snap.pos_ned_m[i], e.pos_ned_m)
        np.testing.assert_array_equal(snap.vel_ned_m_s[i], e.vel_ned_m_s)
        np.testing.assert_array_equal(snap.acc_ned_m_s2[i], e.acc_ned_m_s2)
        # sigma is the largest eigenvalue of the filtered position covariance (no eigvalsh
        # at run time: the axes share one block, so it is its [0, 0] element)
        top = np.linalg.eigvalsh(e.pos_cov[:ndim, :ndim])[-1]
        assert snap.pos_sigma_m[i] == pytest.approx(np.sqrt(top), rel=1e-12)
        assert snap.radius_m[i] == pytest.approx(e.radius_m)
        assert snap.age_s[i] == pytest.approx(e.age_s)
        assert (snap.polygons[i] is None) == (e.polygon is None)
    assert snap.has_polygons


def test_snapshot_does_not_delete_and_prune_is_explicit():
    cfg = EstimationConfig(coast_after_s=0.5, delete_after_s=2.0)
    table = TrackTable(cfg)
    table.ingest(meas(0.0, track_id="old"), T0)
    table.ingest(meas(1.5, track_id="new"), T0 + 1.5)
    late = T0 + 2.5
    snap = table.snapshot(late)
    assert sorted(snap.ids.tolist()) == ["new", "old"] and len(table) == 2
    assert dict(zip(snap.ids, snap.status, strict=True))["old"] == "coasting"
    assert table.counters["deleted"] == 0
    assert table.prune(late) == 1
    assert table.snapshot(late).ids.tolist() == ["new"] and table.counters["deleted"] == 1
    assert table.prune(late) == 0


def test_snapshot_of_an_empty_table():
    snap = TrackTable().snapshot(T0)
    assert len(snap) == 0 and snap.pos_ned_m.shape == (0, 3) and not snap.has_polygons
    assert newest_goal(snap) is None and len(snapshot_obstacles(snap, 2)) == 0


def test_snapshot_converters_build_the_planners_types():
    table = TrackTable(EstimationConfig(ndim=2, k_sigma=1.0))
    table.ingest(meas(0.0, (5.0, 6.0, -1.0), "g", "goal", vel=(1.0, 0.0, 0.0),
                      source_key="apf/v1/goal"), T0)
    table.ingest(meas(0.5, (9.0, 9.0, -1.0), "g2", "goal", source_key="apf/v2/goal"), T0 + 0.5)
    table.ingest(meas(0.0, (1.0, 2.0, 0.0), "s", shape=("sphere", 0.5)), T0)
    table.ingest(meas(0.0, (3.0, 4.0, 0.0), "p", shape=("polygon", SQUARE)), T0)
    snap = table.snapshot(T0 + 0.5)
    row = newest_goal(snap, "apf/v1/goal")
    assert row is not None and snap.ids[row] == "g"
    assert snap.ids[newest_goal(snap)] == "g2"  # newest of any key
    target = goal_target(snap, row, 2)
    assert isinstance(target, TargetState)
    np.testing.assert_allclose(target.pos_m, [5.5, 6.0])
    np.testing.assert_allclose(target.vel_m_s, [1.0, 0.0])
    obs = snapshot_obstacles(snap, 2)
    assert isinstance(obs, Obstacles) and obs.ids == ("s", "p") and obs.pos_m.shape == (2, 2)
    ref = to_obstacles(table.estimates(T0 + 0.5), 2)
    np.testing.assert_array_equal(obs.pos_m, ref.pos_m)
    np.testing.assert_array_equal(obs.radius_m, ref.radius_m)
    assert obs.polygons is not None and obs.polygons[0] is None
    np.testing.assert_array_equal(obs.polygons[1], SQUARE)
    only_s = snapshot_obstacles(snap, 3, mask=snap.ids == "s")
    assert only_s.ids == ("s",) and only_s.polygons is None and only_s.pos_m.shape == (1, 3)
    with pytest.raises(ValueError, match="ndim"):
        goal_target(snap, row, 4)


# ------------------------------------------------------------- batched ingest
def test_ingest_many_equals_ingesting_one_by_one():
    """A messy stream (repeats of an id in one batch, duplicates, late samples, outliers,
    skewed clocks, tentative deletions, re-initialisations) gives the same results,
    counters and snapshot through ingest_many as through ingest."""
    rng = np.random.default_rng(11)
    cfg = EstimationConfig(ndim=3, max_consecutive_gated=3, max_tracks=15)
    one, many = TrackTable(cfg), TrackTable(cfg)
    t, last, n_total = 0.0, {}, 0
    for _ in range(60):
        batch, nows = [], []
        for _ in range(int(rng.integers(1, 40))):
            t += rng.exponential(0.003)
            i = int(rng.integers(20))
            stamp = t + rng.normal(0.0, 0.02)
            if rng.random() < 0.05 and i in last:
                stamp = last[i]
            if rng.random() < 0.01:
                stamp = t + rng.choice([-100.0, 100.0])
            last[i] = stamp
            pos = np.array([i * 10.0 + stamp, np.sin(stamp), 0.5 * i])
            if rng.random() < 0.05:
                pos = pos + rng.normal(0.0, 100.0, 3)
            if i == 7 and stamp > 1.0:
                pos = pos + np.array([80.0, 0.0, 0.0])  # the object jumps: re-initialised
            vel = np.array([1.0, np.cos(stamp), 0.0]) if i % 3 == 0 else None
            batch.append(Measurement(f"o{i}", "obstacle", T0 + stamp, pos, vel,
                                     pos_std_m=float(rng.uniform(0.05, 0.5))))
            nows.append(T0 + t)
        n_total += len(batch)
        expected = [one.ingest(m, now) for m, now in zip(batch, nows, strict=True)]
        assert many.ingest_many(batch, nows) == expected
        one.prune(T0 + t)
        many.prune(T0 + t)
    assert one.counters == many.counters
    assert sum(one.counters[c] for c in OUTCOME_COUNTERS) == n_total
    a, b = one.snapshot(T0 + t), many.snapshot(T0 + t)
    order = np.argsort(a.ids.astype(str))
    order_b = np.argsort(b.ids.astype(str))
    np.testing.assert_array_equal(a.ids[order], b.ids[order_b])
    np.testing.assert_allclose(a.pos_ned_m[order], b.pos_ned_m[order_b], rtol=1e-12)
    np.testing.assert_allclose(a.pos_sigma_m[order], b.pos_sigma_m[order_b], rtol=1e-12)
    assert one.counters["reinitialised"] > 0 and one.counters["rejected_full"] > 0


def test_rows_stay_consistent_through_growth_and_deletions():
    """Creating 300 tracks (storage grows from 64 rows), deleting every third, creating
    more: every id still maps to its own state."""
    table = TrackTable(EstimationConfig(ndim=2, delete_after_s=1.0, coast_after_s=0.5))
    for i in range(300):
        t = 0.0 if i % 3 else -0.5
        table.ingest(meas(t, (float(i), 0.0, 0.0), f"o{i}"), T0)
    assert table.prune(T0 + 0.6) == 100
    for i in range(300, 350):
        table.ingest(meas(0.6, (float(i), 0.0, 0.0), f"o{i}"), T0 + 0.6)
    snap = table.snapshot(T0 + 0.6)
    assert len(snap) == 250
    got = dict(zip(snap.ids.tolist(), snap.pos_ned_m[:, 0].tolist(), strict=True))
    assert got == {f"o{i}": float(i) for i in range(350) if i >= 300 or i % 3}


# -------------------------------------------------------------------- eviction
def test_threat_distance_closed_form():
    # head-on at 50 m/s from 100 m: within 2 s it reaches the vehicle
    d = threat_distance(np.array([[100.0, 0.0]]), np.array([[-50.0, 0.0]]), np.array([1.0]),
                        2.0)
    assert d[0] == pytest.approx(-1.0)
    # receding: the closest approach is now; passing at 3 m: the miss distance
    d = threat_distance(np.array([[10.0, 0.0], [-10.0, 3.0]]),
                        np.array([[5.0, 0.0], [10.0, 0.0]]), np.zeros(2), 2.0)
    np.testing.assert_allclose(d, [10.0, 3.0])


def test_a_full_table_of_far_fakes_never_refuses_the_obstacle_ahead():
    """Issue 12 item 6: 1,200 fake ids kept alive fill the 1,000-track table; a real
    obstacle 2 m ahead of the vehicle is still taken (a far fake is evicted), and so is
    every later update of it; each eviction and refusal is counted."""
    cfg = EstimationConfig(ndim=2)
    table = TrackTable(cfg)
    table.set_vehicle(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    rng = np.random.default_rng(2)
    fakes = [(f"fake{i}", rng.uniform(50.0, 500.0) * np.array([np.cos(a), np.sin(a), 0.0]))
             for i, a in enumerate(rng.uniform(0, 2 * np.pi, 1200))]
    for k in range(3):  # kept alive: three rounds of all 1,200 ids
        res = table.ingest_many([meas(0.1 * k, p, f, source_key=f"apf/world/obstacles/{f}")
                                 for f, p in fakes], T0 + 0.1 * k)
        assert sum(ok for ok, _ in res) >= 1000
    assert len(table) == 1000
    assert table.counters["evicted"] > 0 and table.counters["rejected_full"] > 0
    evicted = table.counters["evicted"]
    ok, reason = table.ingest(meas(0.35, (2.0, 0.0, 0.0), "real",
                                   source_key="apf/world/obstacles/real"), T0 + 0.35)
    assert ok, reason
    assert table.counters["evicted"] == evicted + 1  # the farthest fake made room
    for k in range(5):  # the fakes keep coming; the real one stays
        table.ingest_many([meas(0.4 + 0.1 * k, p, f, source_key=f"apf/world/obstacles/{f}")
                           for f, p in fakes], T0 + 0.4 + 0.1 * k)
        assert table.ingest(meas(0.45 + 0.1 * k, (2.0, 0.0, 0.0), "real",
                                 source_key="apf/world/obstacles/real"),
                            T0 + 0.45 + 0.1 * k)[0]
    snap = table.snapshot(T0 + 0.9)
    obs = snapshot_obstacles(snap, 2)
    assert "real" in obs.ids
    clearance = np.linalg.norm(obs.pos_m, axis=1) - obs.radius_m
    assert obs.ids[int(np.argmin(clearance))] == "real"
    assert len(table) == 1000
    counted = sum(table.counters[c] for c in OUTCOME_COUNTERS)
    assert counted == 8 * 1200 + 6


def test_a_far_new_obstacle_cannot_evict_closer_ones():
    table = TrackTable(EstimationConfig(ndim=2, max_tracks=3))
    table.set_vehicle(np.zeros(3))
    for i, x in enumerate((5.0, 10.0, 20.0)):
        assert table.ingest(meas(0.0, (x, 0.0, 0.0), f"o{i}"), T0)[0]
    ok, reason = table.ingest(meas(0.0, (30.0, 0.0, 0.0), "far"), T0)
    assert not ok and "new track refused" in reason and table.counters["rejected_full"] == 1
    assert table.ingest(meas(0.0, (15.0, 0.0, 0.0), "mid"), T0)[0]
    assert sorted(table.snapshot(T0).ids.tolist()) == ["mid", "o0", "o1"]
    assert table.counters["evicted"] == 1


def test_goals_are_capped_and_never_evicted_by_obstacles():
    table = TrackTable(EstimationConfig(ndim=2, max_tracks=4, max_goal_tracks=2))
    table.set_vehicle(np.zeros(3))
    assert table.ingest(meas(0.0, (100.0, 0, 0), "g1", "goal"), T0)[0]
    assert table.ingest(meas(0.0, (200.0, 0, 0), "g2", "goal"), T0)[0]
    ok, reason = table.ingest(meas(0.0, (1.0, 0, 0), "g3", "goal"), T0)
    assert not ok and "goal track quota" in reason
    assert table.ingest(meas(0.0, (50.0, 0, 0), "o1"), T0)[0]
    assert table.ingest(meas(0.0, (60.0, 0, 0), "o2"), T0)[0]
    assert table.ingest(meas(0.0, (1.0, 0, 0), "o3"), T0)[0]  # evicts o2, not a goal
    assert sorted(table.snapshot(T0).ids.tolist()) == ["g1", "g2", "o1", "o3"]


def test_without_the_vehicle_position_only_a_coasting_track_is_evicted():
    table = TrackTable(EstimationConfig(ndim=2, max_tracks=2, coast_after_s=0.5))
    table.ingest(meas(0.0, track_id="a"), T0)
    table.ingest(meas(0.4, track_id="b"), T0 + 0.4)
    ok, reason = table.ingest(meas(0.45, track_id="c"), T0 + 0.45)
    assert not ok and "vehicle position unknown" in reason
    assert table.ingest(meas(0.6, track_id="c"), T0 + 0.6)[0]  # 'a' is coasting now
    assert sorted(table.snapshot(T0 + 0.6).ids.tolist()) == ["b", "c"]


# ------------------------------------------------------- stale stamps (12.9)
def test_stamps_lagging_beyond_the_configured_age_are_refused_at_decode():
    """Issue 12 item 9: with the daemon's limits (from the config) an obstacle whose stamps
    lag 3-5 s is refused by the codec with its reason; with delete_after_s = 3 s the old
    defaults let it in, and every tick deleted it."""
    cfg = EstimationConfig()  # max_age_s 5, delete_after_s 3
    limits = CodecLimits.for_estimation(cfg)
    assert limits.max_age_s == 3.0
    now = T0 + 100.0
    for lag in (3.2, 4.0, 4.9):
        payload = encode_track("obs", "obstacle", [1, 2, 0], stamp=now - lag)
        (d,) = decode(payload, now, limits)
        assert d.reason == f"stamp {lag:.1f} s in the past (max age 3.0 s)"
        (d,) = decode(payload, now)  # the codec's own defaults: accepted ...
        table = TrackTable(cfg)
        assert d.measurement is not None and table.ingest(d.measurement, now) == (
            False, f"stamp {lag:.3f} s old (max age 3.0 s)")  # ... but not by the table
    assert json.loads(encode_track("o", "obstacle", [0, 0, 0]))["id"] == "o"


# --------------------------------------------------------- wall-clock step
def test_a_wall_clock_step_rebases_the_tracks_instead_of_deleting_them():
    """The CI failure: a 3 s step of the wall clock made every track 3 s older at once and
    prune deleted the goal. With the clocks observed each tick, stamps are re-based."""
    cfg = EstimationConfig(ndim=2, delete_after_s=3.0)
    table, naive = TrackTable(cfg), TrackTable(cfg)
    mono, wall = 500.0, T0
    for _ in range(20):  # 1 s of ticks at 20 Hz, the goal stamped by the same wall clock
        mono, wall = mono + 0.05, wall + 0.05
        assert table.observe_clocks(wall, mono) == 0.0
        for tab in (table, naive):
            tab.ingest(Measurement("g", "goal", wall, np.array([wall - T0, 0.0, 0.0]),
                                   pos_std_m=0.1), wall)
    mono, wall = mono + 0.05, wall + 0.05 + 3.5  # the wall clock jumps 3.5 s ahead
    step = table.observe_clocks(wall, mono)
    assert step == pytest.approx(3.5) and table.counters["clock_steps"] == 1
    assert naive.prune(wall) == 1                # what happened before: the goal is gone
    assert table.prune(wall) == 0
    snap = table.snapshot(wall)
    assert snap.age_s[0] == pytest.approx(0.05)
    # the next sample, stamped by the stepped clock, continues the track
    ok, reason = table.ingest(Measurement("g", "goal", wall, np.array([1.05, 0.0, 0.0]),
                                          pos_std_m=0.1), wall)
    assert ok, reason
    # slow drift (NTP slewing, 1 ms per tick) is followed, not counted
    for _ in range(100):
        mono, wall = mono + 0.05, wall + 0.051
        assert table.observe_clocks(wall, mono) == 0.0
    assert table.counters["clock_steps"] == 1
