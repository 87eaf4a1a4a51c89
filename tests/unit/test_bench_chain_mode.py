"""The bench's chain mode: a scenario through the daemon's own tick offline, scored by
the same outcome code as the exact mode. The vehicle is the tests' FlightLink (the mock's
flight rules on the chain's clock) until ``sitl.simlink`` is on main."""

from __future__ import annotations

import numpy as np
import pytest
from flight_link import FlightLink

from apf_mav.bench.chain_mode import companion_config, run_chain_mode, supports
from apf_mav.bench.modes import ChainRunner, ExactRunner
from apf_mav.scenario import Scenario

pytestmark = pytest.mark.unit


def flight(clock: object, start: list[float]) -> FlightLink:
    return FlightLink(clock.monotonic, start_ned_m=start)  # type: ignore[attr-defined]


def scene(ndim: int, obstacles: list[dict] | None = None) -> Scenario:
    z = [-10.0] if ndim == 3 else []
    return Scenario.from_dict({
        "name": f"chain{ndim}", "ndim": ndim, "duration_s": 15.0, "dt_s": 0.1,
        "robot": {"position": [0.0, 0.0, *z], "radius_m": 0.5},
        "planner": {"model": "ge_cui2002", "vehicle": {"max_speed_m_s": 2.0,
                                                        "max_accel_m_s2": 2.0}},
        "goal": {"motion": "constant_acceleration", "position": [6.0, 0.0, *z]},
        "obstacles": obstacles or [
            {"id": "far", "motion": "constant_acceleration", "position": [3.0, 8.0, *z],
             "shape": {"type": "sphere", "radius": 0.5}}]})


@pytest.mark.parametrize("ndim", [2, 3])
def test_the_chain_mode_flies_the_daemon_to_the_goal(ndim: int) -> None:
    sc = scene(ndim)
    cfg = companion_config(sc)
    assert cfg.vehicle.ndim == ndim and cfg.loop.planner_dt_s == sc.spec.dt_s
    assert cfg.engage.takeoff_altitude_m == (10.0 if ndim == 3 else 2.5)
    out = run_chain_mode(sc, seed=1, make_link=flight)
    # scored on the true states from ENGAGED to the end of the scenario (20 Hz ticks)
    assert out.steps > 0.8 * 15.0 * 20.0
    assert out.duration_s == pytest.approx(15.0, abs=0.06)
    assert out.captured and out.collisions == 0
    # the clearance to the still sphere at (3, 8): at most the start's, at least the
    # straight line's (|(3, 8)| - 1 = 7.54 at the start, 8 - 1 = 7 abeam)
    assert out.min_clearance_m is not None and 6.5 < out.min_clearance_m < 7.6
    # the vehicle's own velocity response: it lands softer than 0.5 m/s but not exactly
    assert out.final_velocity_error_m_s is not None and out.final_velocity_error_m_s < 0.5


def test_same_seed_same_outcome_and_the_noise_matters() -> None:
    sc = scene(2)
    a = run_chain_mode(sc, seed=5, make_link=flight)
    b = run_chain_mode(sc, seed=5, make_link=flight)
    c = run_chain_mode(sc, seed=6, make_link=flight)
    assert a == b
    assert a.path_length_m != c.path_length_m


def test_the_chain_mode_refuses_chasers_and_reports_why_it_is_unavailable() -> None:
    chaser = scene(2, [{"id": "c", "motion": "chaser", "position": [5.0, 5.0],
                        "max_speed_m_s": 1.0, "max_accel_m_s2": 1.0}])
    assert not supports(chaser) and not ChainRunner().supports(chaser)
    assert ExactRunner().supports(chaser)
    with pytest.raises(ValueError, match="chasers"):
        run_chain_mode(chaser, seed=0, make_link=flight)
    status = ChainRunner().status()
    try:
        import sitl.simlink  # noqa: F401
    except ImportError:
        assert not status.available and "sitl.simlink" in status.detail
    else:
        assert status.available


def test_exact_and_chain_modes_score_alike_on_an_easy_scenario() -> None:
    sc = scene(2)
    exact = ExactRunner().run(sc, seed=0)
    chain = run_chain_mode(sc, seed=0, make_link=flight)
    assert exact.captured and chain.captured
    assert np.isclose(exact.duration_s, chain.duration_s, atol=0.1)
    # the same straight flight, give or take the vehicle's lag and the noise
    assert chain.path_length_m == pytest.approx(exact.path_length_m, rel=0.35)
