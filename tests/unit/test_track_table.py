"""Track table: lifecycle, counters, skew, radius inflation, config, planner converters."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from apf_mav.core.types import Obstacles, TargetState
from apf_mav.estimation import (
    COUNTER_NAMES,
    OUTCOME_COUNTERS,
    EstimationConfig,
    Measurement,
    TrackTable,
    to_obstacles,
    to_target,
)

pytestmark = pytest.mark.unit

T0 = 1_000_000.0


def meas(t, pos=(0.0, 0.0, 0.0), track_id="o1", role="obstacle", std=0.1, shape=None,
         source_key="apf/world/obstacles/o1"):
    return Measurement(track_id, role, T0 + t, np.asarray(pos, float), pos_std_m=std,
                       shape=shape, source_key=source_key)


def test_counters_start_at_zero_with_all_names():
    table = TrackTable()
    assert table.counters == dict.fromkeys(COUNTER_NAMES, 0)
    assert {"accepted", "rejected_gate", "dropped_old", "dropped_duplicate", "rejected_skew",
            "created", "deleted"} <= set(table.counters)


def test_tentative_until_m_of_n_then_confirmed():
    table = TrackTable(EstimationConfig(confirm_m=3, confirm_n=5))
    statuses = []
    for k in range(4):
        table.ingest(meas(0.05 * k), T0 + 0.05 * k)
        statuses.append(table.estimates(T0 + 0.05 * k)[0].status)
    assert statuses == ["tentative", "tentative", "confirmed", "confirmed"]
    assert table.counters["created"] == 1 and table.counters["confirmed"] == 1


def test_tentative_track_that_misses_m_of_n_is_deleted():
    """M=3 of N=4: a new track whose next two measurements are wild is dropped, since it
    can no longer reach 3 hits in 4."""
    table = TrackTable(EstimationConfig(confirm_m=3, confirm_n=4))
    table.ingest(meas(0.0), T0)
    assert table.ingest(meas(0.05, (80.0, 0, 0)), T0 + 0.05)[0] is False
    assert len(table) == 1
    assert table.ingest(meas(0.10, (-80.0, 0, 0)), T0 + 0.10)[0] is False
    assert len(table) == 0
    assert table.counters["deleted"] == 1 and table.counters["rejected_gate"] == 2


def test_coasting_then_deleted_and_covariance_grows():
    cfg = EstimationConfig(coast_after_s=0.5, delete_after_s=2.0)
    table = TrackTable(cfg)
    for k in range(5):
        table.ingest(meas(0.05 * k, (0.1 * k, 0, 0)), T0 + 0.05 * k)
    last = T0 + 0.2
    fresh = table.estimates(last + 0.1)[0]
    coasting = table.estimates(last + 1.0)[0]
    assert fresh.status == "confirmed" and coasting.status == "coasting"
    assert np.trace(coasting.pos_cov) > np.trace(fresh.pos_cov)
    assert coasting.radius_m > fresh.radius_m
    assert table.estimates(last + 1.99)  # still alive just before the timeout
    assert table.estimates(last + 2.01) == []
    assert table.counters["deleted"] == 1 and len(table) == 0


def test_stamps_outside_the_skew_budget_are_rejected():
    cfg = EstimationConfig(skew_budget_s=0.5, max_age_s=5.0, delete_after_s=8.0)
    table = TrackTable(cfg)
    ok, reason = table.ingest(meas(3600.0), T0)
    assert not ok and reason == "stamp 3600.000 s in the future (skew budget 0.5 s)"
    ok, reason = table.ingest(meas(-6.0), T0)
    assert not ok and reason == "stamp 6.000 s old (max age 5.0 s)"
    # a stamp older than delete_after_s would be deleted by the next prune: refused
    short = TrackTable(EstimationConfig(max_age_s=5.0, delete_after_s=3.0))
    assert short.ingest(meas(-4.0), T0) == (False, "stamp 4.000 s old (max age 3.0 s)")
    assert table.ingest(meas(0.4), T0)[0]  # inside the budget
    assert table.counters["rejected_skew"] == 2 and table.counters["accepted"] == 1


def test_radius_is_shape_radius_plus_k_sigma():
    """First measurement with position std s: sigma = s at age 0, radius = r + k s."""
    table = TrackTable(EstimationConfig(k_sigma=3.0, ndim=3))
    table.ingest(meas(0.0, std=0.2, shape=("sphere", 1.5)), T0)
    est = table.estimates(T0)[0]
    assert est.radius_m == pytest.approx(1.5 + 3.0 * 0.2)
    np.testing.assert_allclose(est.pos_cov, np.eye(3) * 0.04)
    table_k0 = TrackTable(EstimationConfig(k_sigma=0.0))
    table_k0.ingest(meas(0.0, std=0.2, shape=("sphere", 1.5)), T0)
    assert table_k0.estimates(T0)[0].radius_m == pytest.approx(1.5)


def test_polygon_shape_is_carried_to_the_estimate():
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    table = TrackTable(EstimationConfig(k_sigma=2.0))
    table.ingest(meas(0.0, std=0.1, shape=("polygon", square)), T0)
    est = table.estimates(T0)[0]
    np.testing.assert_array_equal(est.polygon, square)
    assert est.radius_m == pytest.approx(2.0 * 0.1)  # inflation only


def test_tracks_are_per_source_key_role_and_id():
    table = TrackTable()
    table.ingest(meas(0.0, (0, 0, 0), source_key="apf/world/obstacles/radar1"), T0)
    table.ingest(meas(0.0, (50, 0, 0), source_key="apf/world/obstacles/radar2"), T0)
    table.ingest(meas(0.0, (9, 9, 0), role="goal"), T0)
    assert len(table) == 3 and table.counters["created"] == 3


def test_table_full_refuses_new_tracks_but_updates_old_ones():
    table = TrackTable(EstimationConfig(max_tracks=2))
    assert table.ingest(meas(0.0, track_id="a"), T0)[0]
    assert table.ingest(meas(0.0, track_id="b"), T0)[0]
    ok, reason = table.ingest(meas(0.0, track_id="c"), T0)
    assert not ok and reason is not None and "table full" in reason
    assert table.ingest(meas(0.05, track_id="a"), T0 + 0.05)[0]
    assert table.counters["rejected_full"] == 1


def test_track_that_jumps_is_reinitialised_after_consecutive_gating():
    table = TrackTable(EstimationConfig(max_consecutive_gated=3))
    for k in range(10):
        table.ingest(meas(0.05 * k), T0 + 0.05 * k)
    results = [table.ingest(meas(0.5 + 0.05 * k, (40.0, 0, 0)), T0 + 0.5 + 0.05 * k)[0]
               for k in range(3)]
    assert results == [False, False, True]
    assert table.counters["reinitialised"] == 1 and table.counters["created"] == 1
    est = table.estimates(T0 + 0.6)[0]
    assert est.pos_ned_m[0] == pytest.approx(40.0) and est.status == "tentative"


def test_velocity_measurement_is_used():
    """With velocity measured the velocity estimate is right from the first sample."""
    table = TrackTable(EstimationConfig(ndim=2))
    table.ingest(Measurement("g", "goal", T0, np.zeros(3), np.array([3.0, -1.0, 0.0]),
                             pos_std_m=0.1, vel_std_m_s=0.05), T0)
    est = table.estimates(T0)[0]
    np.testing.assert_allclose(est.vel_ned_m_s, [3.0, -1.0, 0.0])


def test_many_tracks_are_predicted_together_and_independently():
    table = TrackTable(EstimationConfig(ndim=2))
    for i in range(300):
        table.ingest(meas(0.0, (float(i), 0.0, 0.0), track_id=f"o{i}"), T0)
    ests = table.estimates(T0 + 0.2)
    assert [e.track_id for e in ests] == [f"o{i}" for i in range(300)]
    np.testing.assert_allclose([e.pos_ned_m[0] for e in ests], np.arange(300.0))


# --------------------------------------------------------------- config
def test_config_defaults_and_unknown_key_refused():
    cfg = EstimationConfig()
    assert cfg.ndim == 3 and 0 < cfg.gate_probability < 1
    with pytest.raises(ValidationError, match="kalman_q"):
        EstimationConfig.model_validate({"kalman_q": 1.0})


@pytest.mark.parametrize(("field", "value", "words"), [
    ("ndim", 4, "ndim"),
    ("jerk_psd_m2_s5", 0.0, "jerk_psd_m2_s5"),
    ("gate_probability", 1.0, "gate_probability"),
    ("k_sigma", -1.0, "k_sigma"),
])
def test_config_range_errors_name_the_field(field, value, words):
    with pytest.raises(ValidationError, match=words):
        EstimationConfig.model_validate({field: value})


def test_config_relations_are_checked():
    with pytest.raises(ValidationError, match=r"confirm_m \(6\) must be <= confirm_n \(5\)"):
        EstimationConfig(confirm_m=6, confirm_n=5)
    with pytest.raises(ValidationError, match="coast_after_s"):
        EstimationConfig(coast_after_s=5.0, delete_after_s=3.0)


# ------------------------------------------------------------ converters
def test_to_target_and_to_obstacles():
    table = TrackTable(EstimationConfig(ndim=2, k_sigma=1.0))
    table.ingest(Measurement("g", "goal", T0, np.array([5.0, 6.0, -1.0]),
                             np.array([1.0, 0.0, 0.0]), pos_std_m=0.1, vel_std_m_s=0.1), T0)
    table.ingest(meas(0.0, (1.0, 2.0, 0.0), track_id="s", std=0.1, shape=("sphere", 0.5)), T0)
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    table.ingest(meas(0.0, (3.0, 4.0, 0.0), track_id="p", shape=("polygon", square)), T0)
    ests = table.estimates(T0)
    goal = next(e for e in ests if e.role == "goal")
    target = to_target(goal, 2)
    assert isinstance(target, TargetState)
    np.testing.assert_allclose(target.pos_m, [5.0, 6.0])
    np.testing.assert_allclose(target.vel_m_s, [1.0, 0.0])
    obs = to_obstacles(ests, 2)
    assert isinstance(obs, Obstacles) and len(obs) == 2
    assert obs.ids == ("s", "p") and obs.pos_m.shape == (2, 2)
    np.testing.assert_allclose(obs.radius_m, [0.5 + 0.1, 0.1])
    assert obs.polygons is not None and obs.polygons[0] is None
    np.testing.assert_array_equal(obs.polygons[1], square)
    assert len(to_obstacles([goal], 3)) == 0
    with pytest.raises(ValueError, match="ndim"):
        to_target(goal, 4)


@pytest.mark.parametrize(("changes", "reason"), [
    ({"stamp_s": float("nan")}, "stamp is not finite or out of range"),
    ({"pos_ned_m": np.array([0.0, np.inf, 0.0])},
     "position must be 3 finite numbers within the bounds"),
    ({"pos_ned_m": np.zeros(2)}, "position must be 3 finite numbers within the bounds"),
    ({"pos_ned_m": np.array([1e308, 0.0, 0.0])},
     "position must be 3 finite numbers within the bounds"),
    ({"vel_ned_m_s": np.array([np.nan, 0.0, 0.0])},
     "velocity and acceleration must be 3 finite numbers within the bounds"),
    ({"pos_std_m": 0.0}, "position_std must be in [0.001, 10000]"),
    ({"pos_std_m": 1e-200}, "position_std must be in [0.001, 10000]"),
    ({"vel_std_m_s": float("inf")}, "velocity_std must be in [0.001, 1000]"),
])
def test_invalid_measurements_never_reach_a_filter(changes, reason):
    """The codec never builds these; the table still refuses them from any other caller."""
    import dataclasses

    table = TrackTable()
    table.ingest(meas(0.0), T0)
    bad = dataclasses.replace(meas(0.05), **changes)
    assert table.ingest(bad, T0 + 0.05) == (False, reason)
    assert table.counters["rejected_invalid"] == 1 and table.counters["accepted"] == 1
    (est,) = table.estimates(T0 + 0.1)
    assert np.isfinite(est.pos_ned_m).all() and np.isfinite(est.pos_cov).all()


def test_random_stream_keeps_every_estimate_finite_and_the_counters_balanced():
    """2,000 measurements of 20 tracks with jittered, reordered, repeated stamps, outliers
    and skewed clocks: estimates stay finite with symmetric positive semi-definite
    covariances, and each ingest lands in exactly one outcome counter."""
    rng = np.random.default_rng(11)
    table = TrackTable(EstimationConfig(ndim=3, max_consecutive_gated=4))
    outcomes = OUTCOME_COUNTERS
    t, last = 0.0, {}
    for k in range(2000):
        t += rng.exponential(0.01)
        i = int(rng.integers(20))
        stamp = t + rng.normal(0.0, 0.02)
        if rng.random() < 0.05 and i in last:
            stamp = last[i]  # an exact repeat
        if rng.random() < 0.01:
            stamp = t + rng.choice([-100.0, 100.0])  # a wild clock
        last[i] = stamp
        pos = np.array([i * 10.0 + stamp, np.sin(stamp), 0.5 * i])
        if rng.random() < 0.03:
            pos = pos + rng.normal(0.0, 100.0, 3)  # an outlier
        table.ingest(Measurement(f"o{i}", "obstacle", T0 + stamp, pos,
                                 pos_std_m=float(rng.uniform(0.05, 0.5))), T0 + t)
        if k % 50 == 0:
            for e in table.estimates(T0 + t):
                assert np.isfinite(e.pos_ned_m).all() and np.isfinite(e.vel_ned_m_s).all()
                np.testing.assert_allclose(e.pos_cov, e.pos_cov.T, atol=1e-12)
                assert np.linalg.eigvalsh(e.pos_cov).min() >= -1e-12
                assert np.isfinite(e.radius_m) and e.radius_m >= 0
    assert sum(table.counters[c] for c in outcomes) == 2000
    assert table.counters["rejected_skew"] > 0 and table.counters["dropped_duplicate"] > 0
    assert table.counters["rejected_gate"] > 0 and table.counters["dropped_old"] > 0


def test_polygon_track_updates_and_the_latest_shape_wins():
    """Regression: a polygon track's second update used to raise (arrays compared with
    !=). The newest message's shape is the one reported."""
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    table = TrackTable(EstimationConfig(k_sigma=0.0))
    for k in range(3):
        assert table.ingest(meas(0.05 * k, shape=("polygon", square * (k + 1))), T0 + 0.05 * k)[0]
    np.testing.assert_array_equal(table.estimates(T0 + 0.1)[0].polygon, square * 3)
    table.ingest(meas(0.15, shape=("sphere", 2.5)), T0 + 0.15)
    est = table.estimates(T0 + 0.15)[0]
    assert est.polygon is None and est.radius_m == pytest.approx(2.5)
