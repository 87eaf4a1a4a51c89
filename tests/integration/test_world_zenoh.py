"""The world simulator over real Zenoh (tcp/127.0.0.1, free port, scouting off).

A subscriber built from the project's own parts (``TrackSubscriber``, ``codec.decode``,
``estimation.TrackTable``) receives the world's tracks; the estimates converge on the
world's truth; the noise, dropout and latency on the wire are what the config says; the
monitor's clearance and capture in ``summary.json`` match hand-computed values. The
vehicle is a small real stand-in (a parked vehicle), not the mock autopilot: the world
only needs its ``truth()``.
"""

from __future__ import annotations

import csv
import json
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import free_port

from apf_mav.estimation import EstimationConfig, TrackTable
from apf_mav.io.codec import decode
from apf_mav.io.zenoh_io import (
    TrackSubscriber,
    key_goal,
    key_obstacles,
    loopback_settings,
    open_session,
    publish,
)
from apf_mav.scenario import Scenario
from sitl.config import MonitorConfig, WorldConfig
from sitl.world import World

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

WAIT_S = 30.0  # generous: the machine is shared


@dataclass(frozen=True)
class Truth:
    time: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    armed: bool
    mode: str
    landed: bool


@dataclass
class ParkedVehicle:
    """A vehicle standing still at ``pos`` (NED); ``engage()`` makes it armed+OFFBOARD."""

    pos: tuple[float, float, float]
    armed: bool = False
    mode: str = "POSCTL"
    lock: threading.Lock = field(default_factory=threading.Lock)

    def engage(self) -> None:
        with self.lock:
            self.armed, self.mode = True, "OFFBOARD"

    def truth(self) -> Truth:
        with self.lock:
            return Truth(time.monotonic(), np.array(self.pos, float), np.zeros(3), np.zeros(3),
                         self.armed, self.mode, not self.armed)


def moving_scenario(duration_s: float) -> Scenario:
    return Scenario.from_dict({
        "name": "world_test", "ndim": 2, "duration_s": duration_s, "dt_s": 0.1,
        "capture_radius_m": 0.5, "capture_speed_m_s": 0.5,
        "robot": {"position": [0.0, 0.0], "radius_m": 0.5},
        "planner": {"model": "yin2009"},
        "goal": {"motion": "constant_acceleration", "position": [10.0, 5.0],
                 "velocity": [0.5, -0.3], "acceleration": [0.2, 0.1]},
        "obstacles": [
            {"id": "ball", "motion": "constant_acceleration", "position": [-4.0, 2.0],
             "velocity": [2.0, 0.0], "shape": {"type": "sphere", "radius": 1.0}},
            {"id": "box", "motion": "circle", "center": [20.0, 0.0], "radius_m": 3.0,
             "angular_rate_rad_s": 0.5,
             "shape": {"type": "polygon", "vertices": [[-1, -1], [1, -1], [1, 1], [-1, 1]]}},
        ]})


@pytest.fixture
def sessions() -> Iterator[tuple[Any, Any, Any]]:
    """(listener session, world session, world ZenohSettings) over one free port."""
    port = free_port()
    sub_settings = loopback_settings(listen=port)
    world_settings = loopback_settings(connect=port)
    with open_session(sub_settings) as sub_session, open_session(world_settings) as w_session:
        yield sub_session, w_session, world_settings


class Receiver:
    """The companion's input side in miniature: drain, decode, ingest."""

    def __init__(self, session: Any, vehicle: str, estimate: bool = True) -> None:
        self.estimate = estimate
        self.sub = TrackSubscriber(session, [key_goal("apf", vehicle), key_obstacles("apf")])
        self.table = TrackTable(EstimationConfig(ndim=2))
        self.messages: list[tuple[str, Any, float]] = []   # (key, measurement, recv_time)
        self.rejected: list[str] = []

    def poll(self) -> int:
        got = self.sub.drain()
        for key, payload, recv in got:
            for d in decode(payload, recv, source_key=key):
                if d.measurement is None:
                    self.rejected.append(str(d.reason))
                    continue
                self.messages.append((key, d.measurement, recv))
                if self.estimate:
                    self.table.ingest(d.measurement, recv)
        return len(got)


def run_until(pred: Any, rx: Receiver, timeout_s: float = WAIT_S) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, "timed out"
        rx.poll()
        time.sleep(0.005)  # polling period of the receiver loop, not a synchronisation
    rx.poll()


def start_world_on_key(world: World, rx: Receiver, session: Any) -> None:
    """Wait for the held pre-start tracks, then send the start command over Zenoh."""
    world.start()
    run_until(lambda: len(rx.messages) > 0, rx)
    # Held at the t = 0 state: position within 1 m (5 sigma) of it, velocity zero + noise.
    at0 = {"goal": world.scenario.goal.at(0.0).pos}
    at0 |= {o.id: o.motion.at(0.0).pos for o in world.scenario.obstacles}
    for _, m, _ in rx.messages:
        assert np.linalg.norm(m.pos_ned_m[:2] - at0[m.track_id]) < 1.0
        assert np.linalg.norm(m.vel_ned_m_s[:2]) < 1.0
    publish(session, world.start_key, b"{}")
    assert world.started.wait(WAIT_S)


def test_estimates_converge_on_the_world_truth(sessions: Any, tmp_path: Path) -> None:
    sub_session, w_session, zs = sessions
    sc = moving_scenario(duration_s=5.0)
    cfg = WorldConfig(zenoh=zs, after_end="stop", vehicle="uav1", track_rate_hz=20.0,
                      position_std_m=0.1,
                      velocity_std_m_s=0.1, dropout_probability=0.1, latency_ms=50.0,
                      seed=11, start_on="key", out_dir=str(tmp_path))
    rx = Receiver(sub_session, "uav1")
    vehicle = ParkedVehicle((0.0, 0.0, -3.0))
    world = World(sc, w_session, vehicle.truth, cfg)
    try:
        start_world_on_key(world, rx, sub_session)
        run_until(world.done.is_set, rx)
        now = time.time()
        t0 = world.t0_epoch_s
        assert t0 is not None
        ests = {e.track_id: e for e in rx.table.estimates(now)}
    finally:
        summary = world.stop()
        rx.sub.close()
    assert not rx.rejected
    assert set(ests) == {"goal", "ball", "box"}
    t = now - t0
    errors = {}
    for ident, motion in [("goal", sc.goal), ("ball", sc.obstacles[0].motion),
                          ("box", sc.obstacles[1].motion)]:
        truth = motion.at(t)
        e = ests[ident]
        errors[ident] = (float(np.linalg.norm(e.pos_ned_m[:2] - truth.pos)),
                         float(np.linalg.norm(e.vel_ned_m_s[:2] - truth.vel)),
                         float(np.linalg.norm(e.acc_ned_m_s2[:2] - truth.acc)))
    print("estimate errors (pos m, vel m/s, acc m/s^2) after 5 s:", errors)
    for ident, (ep, ev, ea) in errors.items():
        # Stated tolerance after 5 s at 20 Hz (sigma 0.1 m, 0.1 m/s): 0.2 m, 0.3 m/s,
        # 1.0 m/s^2 (the circle's centripetal 0.75 m/s^2 must be estimated too).
        assert ep < 0.2, (ident, ep)
        assert ev < 0.3, (ident, ev)
        assert ea < 1.0, (ident, ea)
    assert summary["scenario"] == "world_test" and summary["planner"] == "yin2009"
    assert summary["captured"] is False
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_noise_dropout_and_latency_on_the_wire(sessions: Any, tmp_path: Path) -> None:
    sub_session, w_session, zs = sessions
    sc = moving_scenario(duration_s=6.0)
    std_p, std_v, p_drop, latency = 0.2, 0.15, 0.3, 0.12
    cfg = WorldConfig(zenoh=zs, after_end="stop", vehicle="uav1", track_rate_hz=25.0,
                      position_std_m=std_p,
                      velocity_std_m_s=std_v, dropout_probability=p_drop,
                      latency_ms=latency * 1000.0, seed=5, start_on="key",
                      plane_z_ned_m=-4.0, out_dir=str(tmp_path))
    rx = Receiver(sub_session, "uav1", estimate=False)
    world = World(sc, w_session, ParkedVehicle((0.0, 0.0, -4.0)).truth, cfg)
    try:
        start_world_on_key(world, rx, sub_session)
        n_pre = len(rx.messages)
        run_until(world.done.is_set, rx)
        run_until(lambda: len(rx.messages) >= world.published, rx)
    finally:
        world.stop()
        rx.sub.close()
    t0 = world.t0_epoch_s
    assert t0 is not None
    motions = {"goal": sc.goal, "ball": sc.obstacles[0].motion, "box": sc.obstacles[1].motion}
    run = [(m, recv) for _, m, recv in rx.messages[n_pre:] if m.stamp_s >= t0 - 1e-6]
    pos_err, vel_err, delays = [], [], []
    per_track: dict[str, int] = dict.fromkeys(motions, 0)
    for m, recv in run:
        truth = motions[m.track_id].at(m.stamp_s - t0)
        pos_err.append(m.pos_ned_m[:2] - truth.pos)
        vel_err.append(m.vel_ned_m_s[:2] - truth.vel)
        delays.append(recv - m.stamp_s)
        per_track[m.track_id] += 1
        assert m.pos_ned_m[2] == -4.0 and m.pos_std_m == std_p and m.vel_std_m_s == std_v
    assert len(rx.messages) == world.published         # nothing lost on the wire itself
    grid = round(6.0 * 25.0) + 1          # samples per track from t = 0 to the duration
    sent = 3 * grid
    kept = len(run)
    drop_rate = 1.0 - kept / sent
    measured = {"position_std_m": float(np.std(pos_err)),
                "velocity_std_m_s": float(np.std(vel_err)),
                "dropout": drop_rate, "latency_min_s": min(delays),
                "latency_median_s": float(np.median(delays)), "n": kept}
    print("measured on the wire:", measured)
    # binomial sd sqrt(p q / n) = 0.022 for n = 453: allow 4 sd
    assert abs(drop_rate - p_drop) < 4 * math.sqrt(p_drop * (1 - p_drop) / sent)
    # sample std of ~600 normal draws: relative sd 1/sqrt(2N) ~ 3 %; allow 15 %
    assert measured["position_std_m"] == pytest.approx(std_p, rel=0.15)
    assert measured["velocity_std_m_s"] == pytest.approx(std_v, rel=0.15)
    # never earlier than the configured latency; the median within a loaded machine's slack
    assert measured["latency_min_s"] >= latency - 2e-3
    assert measured["latency_median_s"] < latency + 0.25
    # stamps sit on the 25 Hz grid from t0 (the true measurement times)
    offsets = np.array([(m.stamp_s - t0) * 25.0 for m, _ in run])
    assert np.allclose(offsets, np.round(offsets), atol=1e-3)


def test_monitor_in_the_loop_matches_hand_clearance(sessions: Any, tmp_path: Path) -> None:
    """A parked vehicle at (0, 1): the ball (r = 1) passes along y = 2 at 2 m/s from
    x = -4, so clearance(t) = hypot(2 t - 4, 1) - 0.5 - 1: contact for |2 t - 4| <= 1.118,
    minimum -0.5 at t = 2 s. A static goal at the vehicle: captured from the first step.
    The world's status JSON on apf/world/status goes waiting/running -> done."""
    sub_session, w_session, zs = sessions
    status_sub = TrackSubscriber(sub_session, ["apf/world/status"])
    data = moving_scenario(4.0).spec.model_dump(mode="json")
    data["obstacles"] = data["obstacles"][:1]
    data["goal"] = {"motion": "waypoints", "waypoints": [[0.0, 1.0]], "speed_m_s": 1.0}
    sc = Scenario.from_dict(data)
    cfg = WorldConfig(zenoh=zs, after_end="stop", rate_hz=50.0, out_dir=str(tmp_path), seed=1,
                      status_rate_hz=5.0)
    statuses: list[dict[str, Any]] = []
    with status_sub, World(sc, w_session, ParkedVehicle((0.0, 1.0, -2.0)).truth, cfg,
                           monitor=MonitorConfig(planner="external")) as world:
        end = time.monotonic() + WAIT_S
        while not (statuses and statuses[-1]["state"] == "done"):
            assert time.monotonic() < end, statuses[-1:]
            statuses += [json.loads(p) for _, p, _ in status_sub.drain()]
            time.sleep(0.02)  # polling period
        assert world.done.wait(WAIT_S)
    running = [st for st in statuses if st["state"] == "running"]
    assert running and {"t_s", "duration_s", "collisions", "min_clearance_m", "captured",
                        "vehicles"} <= set(running[-1])
    assert set(running[-1]["vehicles"]) == {"uav1"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    with (tmp_path / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == world.monitor.steps > 10
    hand = [math.hypot(2.0 * float(r["t"]) - 4.0, 1.0) - 1.5 for r in rows]
    for r, h in zip(rows, hand, strict=True):
        assert float(r["min_clearance_m"]) == pytest.approx(h, abs=1e-9)
        assert float(r["robot_y"]) == 1.0 and float(r["robot_z"]) == -2.0
    assert summary["collisions"] == sum(h <= 0.0 for h in hand) > 0
    assert summary["min_clearance_m"] == pytest.approx(min(hand), abs=1e-12)
    assert min(hand) == pytest.approx(-0.5, abs=0.05)   # sampled near t = 2 s
    assert summary["captured"] is True
    assert summary["time_to_capture_s"] == pytest.approx(float(rows[0]["t"]))
    assert summary["planner"] == "external"
    assert summary["duration_s"] >= 4.0
    assert summary["path_length_m"] == 0.0 and summary["max_speed_m_s"] == 0.0


def test_start_on_armed_waits_for_offboard(sessions: Any) -> None:
    _, w_session, zs = sessions
    vehicle = ParkedVehicle((0.0, 0.0, 0.0))
    cfg = WorldConfig(zenoh=zs, start_on="armed", duration_s=0.5)
    with World(moving_scenario(10.0), w_session, vehicle.truth, cfg) as world:
        # The world keeps waiting (and publishing held tracks) while not engaged.
        assert not world.started.wait(0.5)
        assert world.status()["state"] == "waiting"
        vehicle.engage()
        assert world.started.wait(WAIT_S)
        assert world.done.wait(WAIT_S)
    assert world.summary()["duration_s"] >= 0.5


def run_once(sessions: Any, seed: int) -> list[tuple[Any, ...]]:
    sub_session, w_session, zs = sessions
    cfg = WorldConfig(zenoh=zs, track_rate_hz=20.0, position_std_m=0.3, velocity_std_m_s=0.2,
                      dropout_probability=0.3, latency_ms=30.0, seed=seed, start_on="key",
                      duration_s=1.0, status_rate_hz=0.0)
    rx = Receiver(sub_session, "uav1", estimate=False)
    world = World(moving_scenario(10.0), w_session, ParkedVehicle((0.0, 0.0, 0.0)).truth, cfg)
    try:
        start_world_on_key(world, rx, sub_session)
        run_until(world.done.is_set, rx)
        run_until(lambda: len(rx.messages) >= world.published, rx)
    finally:
        world.stop()
        rx.sub.close()
    t0 = world.t0_epoch_s
    assert t0 is not None
    return sorted((m.track_id, round((m.stamp_s - t0) * 20.0), *m.pos_ned_m, *m.vel_ned_m_s)
                  for _, m, _ in rx.messages if m.stamp_s >= t0 - 1e-6)


def test_same_seed_same_messages(sessions: Any) -> None:
    """Two runs with one seed put the same measurements on the wire (same samples dropped,
    same noise), however long each waited for its start."""
    first = run_once(sessions, seed=42)
    second = run_once(sessions, seed=42)
    assert len(first) > 20
    assert first == second


@pytest.mark.parametrize("after_end", ["hold", "loop"])
def test_after_the_scenario_end_the_world_holds_or_loops(sessions: Any,
                                                          after_end: str) -> None:
    """A 1 s scenario, then: hold publishes the goal at its t = 1 s position with zero
    velocity; loop publishes the scenario again from t = 0 (its stamps keep growing)."""
    sub_session, w_session, zs = sessions
    sc = moving_scenario(duration_s=1.0)
    cfg = WorldConfig(zenoh=zs, after_end=after_end, position_std_m=0.0,  # type: ignore[arg-type]
                      velocity_std_m_s=0.0, start_on="key", status_rate_hz=0.0)
    rx = Receiver(sub_session, "uav1", estimate=False)
    with World(sc, w_session, ParkedVehicle((0.0, 0.0, 0.0)).truth, cfg) as world:
        start_world_on_key(world, rx, sub_session)
        run_until(world.done.is_set, rx)
        n_done = len(rx.messages)
        t0 = world.t0_epoch_s
        assert t0 is not None
        run_until(lambda: len(rx.messages) > n_done + 3 * 30, rx)  # 1.5 s more at 20 Hz
        assert not world.ended.is_set()  # still running: stop() ends it
    goals = [m for _, m, _ in rx.messages[n_done:]
             if m.track_id == "goal" and m.stamp_s - t0 > 1.0 + 1e-6]  # after the end
    assert len(goals) >= 20
    end = sc.goal.at(1.0).pos
    if after_end == "hold":
        for m in goals:
            np.testing.assert_allclose(m.pos_ned_m[:2], end, atol=1e-6)
            np.testing.assert_allclose(m.vel_ned_m_s[:2], 0.0, atol=1e-9)
    else:
        for m in goals:
            t = (m.stamp_s - t0) % 1.0
            np.testing.assert_allclose(m.pos_ned_m[:2], sc.goal.at(t).pos, atol=1e-3)
        assert any((m.stamp_s - t0) % 1.0 < 0.5 for m in goals)  # back at the start
    assert world.ended.is_set()
