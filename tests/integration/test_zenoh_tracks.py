"""Tracks over real Zenoh: a publisher process at 50 Hz, a 10,000-message burst.

Two sessions meet over tcp/127.0.0.1 on a free port, multicast scouting off. Every
session and process is closed by the test (context managers, fixtures with finally).
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from apf_mav.estimation import EstimationConfig, TrackTable
from apf_mav.io.codec import CodecLimits, decode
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

# These tests are about convergence and back-pressure, not stamp skew: a generous maximum
# age keeps a heavily loaded CI machine (the process starved for seconds) from turning
# them into skew tests.
PATIENT = EstimationConfig(ndim=2, max_age_s=60.0, delete_after_s=60.0)
PATIENT_LIMITS = CodecLimits.for_estimation(PATIENT)


@pytest.fixture
def listener(zenoh_endpoint: str) -> Iterator[object]:
    with open_session(loopback_settings(listen=zenoh_endpoint)) as session:
        yield session


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """Terminate (then kill) the process we started, and close its pipes."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()


def test_publisher_process_at_50hz_estimates_converge(listener, zenoh_endpoint):
    """`apf-mav tracks publish` (a separate process) sends a constant-acceleration target
    with 0.1 m noise at 50 Hz; over the last 100 of 300 samples the subscriber's filter
    has velocity RMSE < 0.3 m/s and acceleration RMSE < 0.6 m/s^2 against the truth."""
    p0, v0, a0 = np.array([1.0, 2.0, 0.0]), np.array([1.5, -0.5, 0.0]), np.array([0.3, 0.2, 0.0])
    epoch = time.time()
    cmd = [sys.executable, "-m", "apf_mav", "-q", "tracks", "publish", "--connect", zenoh_endpoint,
           "--id", "t1", "--rate-hz", "50", "--noise-std", "0.1", "--seed", "1",
           "--position", *map(str, p0), "--velocity", *map(str, v0),
           "--acceleration", *map(str, a0), "--epoch", repr(epoch), "--count", "1000"]
    table = TrackTable(PATIENT)
    vel_err, acc_err = [], []
    with TrackSubscriber(listener, [key_obstacles("apf")], capacity=256) as sub:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            deadline = time.monotonic() + 60.0
            while table.counters["accepted"] < 300 and time.monotonic() < deadline:
                assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
                for key, payload, recv_s in sub.drain():
                    for d in decode(payload, recv_s, PATIENT_LIMITS, source_key=key):
                        assert d.measurement is not None, d.reason
                        ok, _ = table.ingest(d.measurement, recv_s)
                        if ok and table.counters["accepted"] > 200:
                            t = d.measurement.stamp_s
                            (e,) = table.estimates(t)
                            tt = t - epoch
                            vel_err.append(np.linalg.norm(e.vel_ned_m_s[:2] - (v0 + a0 * tt)[:2]))
                            acc_err.append(np.linalg.norm(e.acc_ned_m_s2[:2] - a0[:2]))
                time.sleep(0.005)
        finally:
            _stop(proc)
    assert table.counters["accepted"] >= 300
    vel_rmse = float(np.sqrt(np.mean(np.square(vel_err))))
    acc_rmse = float(np.sqrt(np.mean(np.square(acc_err))))
    print(f"over Zenoh: velocity RMSE {vel_rmse:.3f} m/s, acceleration RMSE {acc_rmse:.3f} m/s^2")
    assert vel_rmse < 0.3
    assert acc_rmse < 0.6
    assert table.counters["created"] == 1 and table.counters["rejected_gate"] == 0


@pytest.mark.parametrize("tick_s", [0.02, 0.2], ids=["50Hz-consumer", "too-slow-consumer"])
def test_burst_of_10000_messages_in_a_second_is_absorbed(listener, zenoh_endpoint, tick_s):
    """10,000 tracks in about a second into a ring of 500. A consumer ticking at 50 Hz
    keeps up; one ten times slower makes the ring drop the oldest samples. Either way
    nothing blocks, and the newest measurement reaches the filter: the final estimate is
    of the last message (age 0), not of a stale one."""
    n, burst_s = 10_000, 1.0
    base = time.time()
    # a target moving at 1 m/s along x; message i is stamped base + i * burst_s / n
    stamps = base + np.arange(n) * (burst_s / n)
    payloads = [encode_track("b1", "obstacle", [s - base, 0.0, 0.0], stamp=float(s),
                             position_std=0.05) for s in stamps]
    table = TrackTable(PATIENT)
    received, ticks, decode_rejects = 0, [], 0
    with open_session(loopback_settings(connect=zenoh_endpoint)) as pub_session, \
            TrackSubscriber(listener, [key_obstacles("apf")], capacity=500) as sub, \
            TrackPublisher(pub_session, key_obstacle("apf", "b1"), block=True) as pub:
        assert pub.wait_matched(20.0)
        done = threading.Event()
        sent_at: list[float] = []

        def burst() -> None:
            t0 = time.monotonic()
            for i, p in enumerate(payloads):
                pub.put(p)
                if i % 100 == 99:  # pace to about n per burst_s
                    time.sleep(max(0.0, t0 + (i + 1) * burst_s / n - time.monotonic()))
            sent_at.append(time.monotonic() - t0)
            done.set()

        thread = threading.Thread(target=burst, name="burst")
        thread.start()
        try:
            deadline = time.monotonic() + 30.0
            last_stamp = float(stamps[-1])
            while time.monotonic() < deadline:
                tick = time.monotonic()
                samples = sub.drain()
                received += len(samples)
                for key, payload, _ in samples:
                    for d in decode(payload, time.time(), PATIENT_LIMITS, source_key=key):
                        if d.measurement is None:
                            decode_rejects += 1
                            continue
                        table.ingest(d.measurement, time.time())
                ticks.append(time.monotonic() - tick)
                table.estimates(time.time())  # the planner's tick
                newest = table.estimates(last_stamp)  # age 0 once the last message is in
                if done.is_set() and newest and newest[0].age_s == 0.0:
                    break
                time.sleep(max(0.0, tick + tick_s - time.monotonic()))
        finally:
            thread.join(timeout=30)
    (e,) = table.estimates(last_stamp)
    print(f"burst, tick {tick_s * 1e3:.0f} ms: sent {n} in {sent_at[0]:.2f} s, "
          f"received {received}, ring dropped {n - received}, "
          f"accepted {table.counters['accepted']}, "
          f"dropped_old {table.counters['dropped_old']}, longest tick {max(ticks) * 1e3:.0f} ms")
    assert decode_rejects == 0
    assert e.age_s == 0.0  # the newest message was ingested: not stale
    assert abs(e.pos_ned_m[0] - (last_stamp - base)) < 0.2
    assert received <= n and table.counters["accepted"] >= 1
    if tick_s >= 0.2:  # 10,000/s x 0.2 s = 2,000 per tick > 500: the ring must drop
        assert received < n


def test_subscriber_over_several_keys_skips_deletes_and_closes_idempotently(listener,
                                                                             zenoh_endpoint):
    from apf_mav.io.zenoh_io import key_goal

    with open_session(loopback_settings(connect=zenoh_endpoint)) as pub_session:
        sub = TrackSubscriber(listener, [key_goal("apf", "v1"), key_obstacles("apf")],
                              capacity=16)
        try:
            with TrackPublisher(pub_session, key_goal("apf", "v1"), block=True) as goal, \
                    TrackPublisher(pub_session, key_obstacle("apf", "o1"), block=True) as obs:
                assert goal.wait_matched(20.0) and obs.wait_matched(20.0)
                goal.put(b"goal-1")
                pub_session.delete(key_obstacle("apf", "o1"))  # a DELETE sample
                obs.put(b"obstacle-1")
                got: list[tuple[str, bytes]] = []
                deadline = time.monotonic() + 20.0
                while len(got) < 2 and time.monotonic() < deadline:
                    got += [(k, p) for k, p, _ in sub.drain()]
                    time.sleep(0.01)
            assert sorted(got) == [("apf/v1/goal", b"goal-1"),
                                   ("apf/world/obstacles/o1", b"obstacle-1")]
        finally:
            sub.close()
        sub.close()  # idempotent
        assert sub.drain() == []
    with pytest.raises(ValueError, match="capacity"):
        TrackSubscriber(listener, [key_obstacles("apf")], capacity=0)
