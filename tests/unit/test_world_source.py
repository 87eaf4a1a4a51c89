"""The simulated world behind the track-source seam: the SITL world's messages on a manual
clock (keys, grid stamps, latency, dropout, the pre-start goal, obstacles appearing at
t = 0 with their state, seeded noise)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from apf_mav.companion.clock import ManualClock
from apf_mav.io.codec import decode
from apf_mav.io.encode import encode_track
from apf_mav.scenario import load_scenario
from apf_mav.sim.world_source import SimulatedWorldSource
from sitl.sensor import SensorSettings

pytestmark = pytest.mark.unit

FIG12 = load_scenario("yin2009_fig12")


def drained(source: SimulatedWorldSource, clock: ManualClock, seconds: float,
            step_s: float = 0.05) -> list[tuple[str, dict, float]]:
    out = []
    for _ in range(round(seconds / step_s)):
        clock.advance(step_s)
        out += [(k, json.loads(p), r) for k, p, r in source.drain().tracks]
    return out


def test_messages_are_the_worlds_on_its_keys_and_grid() -> None:
    clock = ManualClock()
    src = SimulatedWorldSource(FIG12, clock, sensor=SensorSettings(rate_hz=20.0))
    wall0 = clock.wall()
    before = drained(src, clock, 1.0)
    # before the start only the goal, where it will start, with no velocity (not yet
    # known how it moves): the companion engages on it
    assert {k for k, _, _ in before} == {"apf/uav1/goal"}
    assert len(before) == 21  # samples at k/20 s for k = 0..20
    goal0 = FIG12.goal.at(0.0).pos
    for _, obj, _ in before:
        assert np.allclose(obj["position"][:2], goal0, atol=0.5)
        assert "velocity" not in obj
    src.start()
    got = drained(src, clock, 1.0)
    keys = {k for k, _, _ in got}
    assert keys == {"apf/uav1/goal", "apf/world/obstacles/obstacle1",
                    "apf/world/obstacles/obstacle2"}
    assert len(got) == 3 * 20  # from t = 0, three tracks
    # the obstacles appear at t = 0 with their t = 0 state, moving (no jump from rest)
    first = {k: o for k, o, _ in reversed(got)}
    ob1 = FIG12.obstacles[0].motion.at(0.0)
    o = first["apf/world/obstacles/obstacle1"]
    assert np.allclose(o["position"][:2], ob1.pos, atol=0.5)
    assert np.allclose(o["velocity"][:2], ob1.vel, atol=0.5)
    for k, obj, recv in got:
        k_grid = (obj["stamp"] - wall0) * 20.0
        assert k_grid == pytest.approx(round(k_grid), abs=1e-4)  # epoch s: ~2e-7 s steps
        assert recv >= obj["stamp"]
        payload = json.dumps(obj, separators=(",", ":")).encode()
        assert payload == encode_track(obj["id"], obj["role"], obj["position"],
                                       velocity=obj["velocity"], stamp=obj["stamp"],
                                       position_std=obj["position_std"],
                                       velocity_std=obj["velocity_std"],
                                       shape=obj.get("shape"))
        (d,) = decode(payload, recv, source_key=k)
        assert d.accepted, d.reason


def test_latency_dropout_and_start() -> None:
    clock = ManualClock()
    sensor = SensorSettings(rate_hz=10.0, latency_s=0.25, dropout_probability=0.3)
    src = SimulatedWorldSource(FIG12, clock, sensor=sensor, seed=5)
    got = drained(src, clock, 5.0)
    for _, obj, recv in got:
        assert recv - obj["stamp"] == pytest.approx(0.25, abs=0.05 + 1e-9)  # one drain step
    kept = src.sensor.samples - src.sensor.dropped
    # every kept sample arrives once its latency has passed (the last 0.25 s still in flight)
    assert 0 <= kept - len(got) <= 3 * 3
    taken = src.sensor.samples
    assert 0.15 < src.sensor.dropped / taken < 0.45
    src.start()
    t0 = src.t0_mono_s
    assert t0 is not None and t0 >= clock.monotonic()
    later = drained(src, clock, 2.0)
    goal = [o for k, o, _ in later if k.endswith("/goal") and o["stamp"] - clock.wall() > -1.0]
    assert goal and np.linalg.norm(goal[-1]["velocity"][:2]) > 0.1  # moving now


def test_same_seed_same_messages_and_a_dropped_track_stops() -> None:
    def run(seed: int) -> list[bytes]:
        clock = ManualClock()
        src = SimulatedWorldSource(FIG12, clock, seed=seed)
        src.start()
        out = []
        for _ in range(40):
            clock.advance(0.05)
            out += [p for _, p, _ in src.drain().tracks]
        src.drop_track("apf/uav1/goal")
        for _ in range(20):
            clock.advance(0.05)
            out += [p for k, p, _ in src.drain().tracks if k.endswith("/goal")]
        return out
    a, b, c = run(1), run(1), run(2)
    assert a == b and a != c
    assert len(a) == 3 * 41  # nothing on the goal key after the drop
