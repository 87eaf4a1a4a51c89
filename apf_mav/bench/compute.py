"""Compute cost: one full planner tick, a Kalman update, a track decode.

Each case is timed call by call with ``time.perf_counter_ns`` after a warm-up; the
result is the median (p50) and 99th percentile (p99) in microseconds. The number of
repetitions adapts to a time budget per case (at least ``min_reps``), so a slow case on a
loaded machine still finishes.

- **tick** (``tick_us``): the daemon's own tick (:class:`apf_mav.bench.daemon_tick
  .FullTick`: :class:`~apf_mav.companion.tick.Tick` stepped as ``apf-mav run`` steps it,
  ENGAGED, N obstacle tracks and one goal in its table): its inputs gathered, every track
  predicted to the tick time in one snapshot, the planner's goal and obstacles, the plan
  with the safety filter, the engagement machine's step, the setpoint, and its MAVLink 2
  SET_POSITION_TARGET_LOCAL_NED encoded with pymavlink (velocity + acceleration, type
  mask 3079), packed to bytes.
- **subgoal tick** (``subgoal_tick_us``): ``Planner.step`` alone, 2-D, 10 obstacles (a
  cup and 7 circles), at 50 Hz with ``[planner.subgoal]`` on at its default rates, so
  the map rebuilds and searches (``apf_mav.core.subgoal``) fall in the p99; no naive
  counterpart.
- **kf_update** (``kf_update_us``): one measurement folded into an existing confirmed
  track (``TrackTable.ingest``: the Kalman predict to the stamp, gate and update).
- **decode** (``decode_us``): one v1 track message (sphere, velocity, acceleration,
  stds) through ``apf_mav.io.codec.decode``, which validates it into a ``Measurement``.
- **naive** (``naive``): the same three cases written from scratch
  (:mod:`apf_mav.bench.naive`: filterpy per track, the field in plain numpy, a pymavlink
  encode), timed in the same run right after each of the project's cases, and
  ``ratio_p50``: every project p50 divided by its naive counterpart's (< 1 = faster than
  the yardstick).
"""

from __future__ import annotations

import gc
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from apf_mav.bench.report import percentiles

log = logging.getLogger(__name__)

TICK_SIZES = (1, 10, 100, 1000)
_T0_S = 1_700_000_000.0  # a UNIX epoch time for the synthetic stamps
_TYPE_MASK_VEL_ACC = 3079


@dataclass(frozen=True, slots=True)
class TimingBudget:
    """Warm-up calls, the minimum and maximum repetitions, and seconds per case."""

    warmup: int = 50
    min_reps: int = 100
    max_reps: int = 5000
    seconds: float = 2.0


QUICK_BUDGET = TimingBudget(warmup=5, min_reps=20, max_reps=500, seconds=0.3)


def time_calls(fn: Callable[[int], object], budget: TimingBudget) -> list[float]:
    """Per-call durations in microseconds of ``fn(rep_index)`` (GC off while timing)."""
    for k in range(budget.warmup):
        fn(k)
    out: list[float] = []
    deadline = time.perf_counter() + budget.seconds
    gc_was = gc.isenabled()
    gc.disable()
    try:
        k = budget.warmup
        while len(out) < budget.max_reps and (
                len(out) < budget.min_reps or time.perf_counter() < deadline):
            t0 = time.perf_counter_ns()
            fn(k)
            out.append((time.perf_counter_ns() - t0) / 1000.0)
            k += 1
    finally:
        if gc_was:
            gc.enable()
    return out


def _table_with_tracks(n_obstacles: int, ndim: int) -> tuple[Any, float, np.ndarray, np.ndarray]:
    """A TrackTable with ``n_obstacles`` confirmed obstacle tracks and one goal track.

    Returns the table, the last stamp, and the obstacles' start positions and velocities
    (each moves at constant velocity from ``_T0_S``).
    """
    from apf_mav.estimation import EstimationConfig, Measurement, TrackTable

    cfg = EstimationConfig(ndim=3 if ndim == 3 else 2, max_tracks=max(1000, n_obstacles + 1))
    table = TrackTable(cfg)
    rng = np.random.default_rng(7)
    pos = rng.uniform(-50.0, 50.0, size=(n_obstacles, 3))
    vel = rng.uniform(-2.0, 2.0, size=(n_obstacles, 3))
    if ndim == 2:
        pos[:, 2] = vel[:, 2] = 0.0
    stamp = _T0_S
    for step in range(cfg.confirm_n):
        stamp = _T0_S + 0.1 * step
        for i in range(n_obstacles):
            table.ingest(Measurement(track_id=f"o{i}", role="obstacle", stamp_s=stamp,
                                     pos_ned_m=pos[i] + vel[i] * 0.1 * step,
                                     vel_ned_m_s=vel[i].copy(), shape=("sphere", 0.5),
                                     source_key="apf/world/obstacles/bench"), stamp)
        table.ingest(Measurement(track_id="g", role="goal", stamp_s=stamp,
                                 pos_ned_m=np.array([20.0, 5.0, 0.0 if ndim == 2 else -10.0]),
                                 vel_ned_m_s=np.array([0.5, 0.0, 0.0]),
                                 source_key="apf/bench/goal"), stamp)
    return table, stamp, pos, vel


def _setpoint_encoder() -> Callable[[np.ndarray, np.ndarray, int], bytes]:
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)

    def encode(vel: np.ndarray, acc: np.ndarray, boot_ms: int) -> bytes:
        msg = mav.set_position_target_local_ned_encode(
            boot_ms & 0xFFFFFFFF, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, _TYPE_MASK_VEL_ACC,
            0.0, 0.0, 0.0, float(vel[0]), float(vel[1]), float(vel[2]),
            float(acc[0]), float(acc[1]), float(acc[2]), 0.0, 0.0)
        return bytes(msg.pack(mav))

    return encode


def bench_tick(n_obstacles: int, budget: TimingBudget, ndim: int = 3) -> dict[str, float | None]:
    """p50/p99 microseconds of the daemon's full tick with ``n_obstacles`` obstacle tracks
    (3-D; ``ndim`` is kept for the callers)."""
    from apf_mav.bench.daemon_tick import FullTick

    return percentiles(time_calls(FullTick(n_obstacles), budget))


def bench_subgoal_tick(budget: TimingBudget) -> dict[str, float | None]:
    """p50/p99 microseconds of ``Planner.step`` at 50 Hz with ``[planner.subgoal]`` on
    (default rates: the map every 0.2 s, a search every 1 s, 100 expansions a second: 2 a
    tick), 2-D, 10 obstacles: a cup of 3 walls with the goal behind it and 7 circles
    around, the robot held inside the cup; the replanning ticks are the p99."""
    from apf_mav.core.params import PlannerConfig
    from apf_mav.core.planner import Obstacles, Planner, RobotState, TargetState

    cfg = PlannerConfig.from_mapping({
        "preset": "bench_tuned_yin2009",
        "vehicle": {"max_speed_m_s": 4.0, "max_accel_m_s2": 4.0, "robot_radius_m": 0.5},
        # the robot is held still: no stall counted (it would give up after 3 stalls and
        # the rest would time the given-up state)
        "goal_scaling": {"enabled": True}, "subgoal": {"enabled": True, "stall_s": 1e9}})
    planner = Planner(cfg, 2)
    walls = [((8.25, 0.0), (0.25, 2.5)), ((6.5, 2.25), (2.0, 0.25)), ((6.5, -2.25), (2.0, 0.25))]
    circles = [(3.0, 4.0), (3.0, -4.0), (10.0, 5.0), (10.0, -5.0), (12.0, 3.5), (5.0, 7.0),
               (5.0, -7.0)]
    pos = np.array([c for c, _ in walls] + circles, dtype=float)
    polys = tuple(np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) for _, (hx, hy) in walls)
    zeros = np.zeros_like(pos)
    obstacles = Obstacles(pos, zeros, zeros.copy(), np.array([0.0] * 3 + [0.6] * 7),
                          polys + (None,) * 7)
    robot = RobotState(pos_m=np.array([4.0, 0.0]), vel_m_s=np.zeros(2))
    goal = TargetState(np.array([12.25, 0.0]), np.zeros(2), np.zeros(2))

    def tick(k: int) -> None:
        planner.step(robot, goal, obstacles, 0.02 * k, 0.02)

    return percentiles(time_calls(tick, budget))


FILTER_SIZES = (10, 1000)


def bench_filter(n_obstacles: int, budget: TimingBudget) -> dict[str, float | None]:
    """p50/p99 microseconds of the safety filter alone (``SafetyFilter.filter_trusted``,
    the planner's call, default ``[planner.safety]``), 3-D: the robot at 1 m/s along x
    asking for 3 m/s^2 along x, two spheres 4-4.5 m ahead either side of its path closing
    at 0.5 m/s (the command is modified at the worst-case stage) and the rest 10-60 m
    away in random directions (screened out); the gaps and normals given, as the planner
    computes them once for the field and the filter."""
    from apf_mav.core.safety import SafetyConfig, SafetyFilter

    rng = np.random.default_rng(n_obstacles)
    flt = SafetyFilter(SafetyConfig(), 3, 4.0, 4.0, 0.5)
    pos, vel, u0 = np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([3.0, 0.0, 0.0])
    dirs = rng.normal(size=(n_obstacles, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    centre = dirs * rng.uniform(10.0, 60.0, (n_obstacles, 1))
    centre[:2] = [[4.0, 0.8, 0.0], [4.5, -0.9, 0.0]]
    radius = np.full(n_obstacles, 0.5)
    off = pos - centre
    dist = np.linalg.norm(off, axis=1)
    gap = dist - radius - 0.5  # surface to surface (the robot's radius too)
    normal = off / dist[:, None]
    obs_vel = rng.normal(0.0, 0.5, (n_obstacles, 3))
    obs_vel[:2] = [[-0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]
    obs_acc, sigma = np.zeros((n_obstacles, 3)), np.full(n_obstacles, 0.05)

    def one(_k: int) -> None:
        flt.filter_trusted(pos, vel, u0, 0.02, gap, normal, obs_vel, obs_acc, sigma)

    return percentiles(time_calls(one, budget))


def bench_kf_update(budget: TimingBudget, ndim: int = 3) -> dict[str, float | None]:
    """p50/p99 microseconds of one Kalman predict + update of an existing track."""
    from apf_mav.estimation import Measurement

    table, last_stamp, pos, vel = _table_with_tracks(1, ndim)
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 0.05, size=(1024, 3))
    if ndim == 2:
        noise[:, 2] = 0.0

    def update(k: int) -> None:
        stamp = last_stamp + 0.02 * (k + 1)
        m = Measurement(track_id="o0", role="obstacle", stamp_s=stamp,
                        pos_ned_m=pos[0] + vel[0] * (stamp - _T0_S) + noise[k % len(noise)],
                        vel_ned_m_s=vel[0].copy(), shape=("sphere", 0.5),
                        source_key="apf/world/obstacles/bench")
        ok, reason = table.ingest(m, stamp)
        if not ok:
            raise RuntimeError(f"kf_update benchmark measurement rejected: {reason}")

    return percentiles(time_calls(update, budget))


def bench_decode(budget: TimingBudget) -> dict[str, float | None]:
    """p50/p99 microseconds of decoding and validating one v1 track message."""
    from apf_mav.io.codec import decode
    from apf_mav.io.encode import encode_track

    payload = encode_track(id="obstacle-17", role="obstacle", stamp=_T0_S,
                           position=[12.5, -3.25, -10.0], velocity=[1.5, 0.25, 0.0],
                           acceleration=[0.1, 0.0, 0.0], position_std=0.2, velocity_std=0.3,
                           shape={"type": "sphere", "radius": 0.8})

    def one(_k: int) -> None:
        out = decode(payload, _T0_S + 0.01)
        if out[0].measurement is None:
            raise RuntimeError(f"decode benchmark message rejected: {out[0].reason}")

    return percentiles(time_calls(one, budget))


def bench_naive_tick(n_obstacles: int, budget: TimingBudget) -> dict[str, float | None]:
    """p50/p99 microseconds of the naive tick with ``n_obstacles`` obstacle tracks."""
    from apf_mav.bench.naive import NaiveTick

    return percentiles(time_calls(NaiveTick(n_obstacles), budget))


def _naive_decode_payload() -> bytes:
    from apf_mav.io.encode import encode_track

    return encode_track(id="obstacle-17", role="obstacle", stamp=_T0_S,
                        position=[12.5, -3.25, -10.0], velocity=[1.5, 0.25, 0.0],
                        acceleration=[0.1, 0.0, 0.0], position_std=0.2, velocity_std=0.3,
                        shape={"type": "sphere", "radius": 0.8})


def _ratio(mine: dict[str, Any], naive: dict[str, Any]) -> float | None:
    a, b = mine.get("p50"), naive.get("p50")
    return float(a) / float(b) if a is not None and b else None


def run_compute(quick: bool, notes: list[str]) -> dict[str, Any]:
    """All compute cases and their naive yardsticks (each right after the project's, so
    both see the same machine); a case whose pieces are missing is null with a note."""
    from apf_mav.bench.naive import naive_decode, naive_kf_update

    budget = QUICK_BUDGET if quick else TimingBudget()
    null = {"p50": None, "p99": None}
    ticks: dict[str, Any] = {}
    naive_ticks: dict[str, Any] = {}
    for n in TICK_SIZES:
        ticks[str(n)] = _guard(f"tick with {n} obstacles", notes, null,
                               partial(bench_tick, n, budget))
        naive_ticks[str(n)] = _guard(f"naive tick with {n} obstacles", notes, null,
                                     partial(bench_naive_tick, n, budget))
    subgoal = _guard("subgoal tick", notes, null, lambda: bench_subgoal_tick(budget))
    safety = {str(n): _guard(f"safety filter with {n} obstacles", notes, null,
                             partial(bench_filter, n, budget)) for n in FILTER_SIZES}
    kf = _guard("Kalman update", notes, null, lambda: bench_kf_update(budget))
    naive_kf = _guard("naive Kalman update", notes, null,
                      lambda: percentiles(time_calls(naive_kf_update(), budget)))
    decode = _guard("track decode", notes, null, lambda: bench_decode(budget))
    naive_dec = _guard("naive track decode", notes, null, lambda: percentiles(
        time_calls(naive_decode(_naive_decode_payload()), budget)))
    return {
        "tick_us": ticks,
        "subgoal_tick_us": subgoal,
        "safety_filter_us": safety,
        "kf_update_us": kf,
        "decode_us": decode,
        "naive": {"tick_us": naive_ticks, "kf_update_us": naive_kf, "decode_us": naive_dec},
        "ratio_p50": {"tick": {n: _ratio(ticks[n], naive_ticks[n]) for n in ticks},
                      "kf_update": _ratio(kf, naive_kf), "decode": _ratio(decode, naive_dec)},
    }


def _guard(what: str, notes: list[str], null: dict[str, None],
           fn: Callable[[], dict[str, float | None]]) -> dict[str, Any]:
    try:
        return fn()
    except (ImportError, AttributeError, RuntimeError, ValueError, TypeError) as exc:
        log.warning("compute benchmark %s not measured: %s", what, exc)
        notes.append(f"compute: {what} not measured: {type(exc).__name__}: {exc}")
        return dict(null)
