"""`apf-mav tracks echo|publish` as real processes over real Zenoh on 127.0.0.1."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from apf_mav.cli import main
from apf_mav.io.encode import encode_batch, encode_track, track_object
from apf_mav.io.zenoh_io import (
    TrackPublisher,
    key_goal,
    key_obstacle,
    loopback_settings,
    open_session,
)

pytestmark = pytest.mark.integration

CLI = [sys.executable, "-m", "apf_mav", "-q", "tracks"]
LINE_KEYS = {"key", "accepted", "reason", "track"}


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _finish(proc: subprocess.Popen[str], timeout_s: float) -> tuple[str, str]:
    """Wait for the process to exit by itself; stop it if it does not. Returns its output."""
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate(timeout=10)
        pytest.fail(f"process did not finish in {timeout_s} s; stderr:\n{err}\nstdout:\n{out}")


def _stop(proc: subprocess.Popen[str]) -> None:
    """Stop a process we started (if still running) and close its pipes."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate(timeout=10)


def test_echo_json_lines_for_single_batch_and_rejected_samples(zenoh_endpoint):
    echo = _start(["echo", "--listen", zenoh_endpoint, "--json", "--count", "6"])
    try:
        with open_session(loopback_settings(connect=zenoh_endpoint)) as session, \
                TrackPublisher(session, key_obstacle("apf", "o1"), block=True) as pub, \
                TrackPublisher(session, key_goal("apf", "v1"), block=True) as goal_pub:
            assert pub.wait_matched(60.0), "echo never subscribed"
            now = time.time()
            pub.put(encode_track("o1", "obstacle", [1, 2, 3], velocity=[0.5, 0, 0], stamp=now,
                                 position_std=0.2, shape={"type": "sphere", "radius": 0.5}))
            batch = [track_object(f"b{i}", "obstacle", [i, 0, 0], stamp=now) for i in range(3)]
            batch[1]["position"] = [1, 2]
            pub.put(encode_batch(batch))
            pub.put(b'{"oops"')
            assert goal_pub.wait_matched(60.0)
            goal_pub.put(encode_track("g", "goal", [9, 9, 0], stamp=now))
            out, err = _finish(echo, 60.0)
    finally:
        _stop(echo)
    assert echo.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) == 6 and all(set(line) == LINE_KEYS for line in lines)
    first = lines[0]
    assert first["key"] == "apf/world/obstacles/o1" and first["accepted"] is True
    assert first["reason"] is None
    assert first["track"] == {"schema": "apf-mav/track/1", "id": "o1", "role": "obstacle",
                              "frame": "local_ned", "position": [1.0, 2.0, 3.0],
                              "velocity": [0.5, 0.0, 0.0], "stamp": now,
                              "position_std": 0.2, "shape": {"type": "sphere", "radius": 0.5}}
    assert [line["accepted"] for line in lines[1:4]] == [True, False, True]
    assert [line["track"]["id"] for line in lines[1:4]] == ["b0", "b1", "b2"]
    assert lines[2]["reason"] == "tracks[1]: position: expected 3 numbers, got 2"
    assert lines[2]["track"]["position"] == [1, 2]  # a rejected track is shown as received
    assert lines[4]["accepted"] is False and lines[4]["track"] is None
    assert lines[4]["reason"].startswith("invalid JSON: ")
    assert lines[5]["key"] == "apf/v1/goal" and lines[5]["track"]["role"] == "goal"


def test_echo_estimate_with_a_publisher_process(zenoh_endpoint):
    """`tracks publish` (50 Hz, noisy, constant velocity) into `tracks echo --json
    --estimate`: every track line is accepted and estimate lines follow about once a
    second with a confirmed state near the true velocity."""
    echo = _start(["echo", "--listen", zenoh_endpoint, "--json", "--estimate", "--ndim", "2",
                   "--count", "150"])
    pub = _start(["publish", "--connect", zenoh_endpoint, "--id", "walker", "--rate-hz", "50",
                  "--velocity", "1.0", "-0.5", "0", "--noise-std", "0.05", "--count", "2000",
                  "--wait-matched", "60"])
    try:
        out, err = _finish(echo, 90.0)
    finally:
        _stop(pub)
        _stop(echo)
    assert echo.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    tracks = [line for line in lines if "estimate" not in line]
    estimates = [line["estimate"] for line in lines if "estimate" in line]
    assert len(tracks) == 150
    assert all(t["accepted"] and t["track"]["id"] == "walker" for t in tracks)
    assert all(t["key"] == "apf/world/obstacles/walker" for t in tracks)
    assert estimates, "no estimate line in 3 s of tracks"
    last = estimates[-1]
    assert {"id", "role", "status", "stamp", "position", "velocity", "acceleration",
            "position_sigma_m", "radius_m", "age_s", "key"} <= set(last)
    assert last["id"] == "walker" and last["status"] == "confirmed"
    assert abs(last["velocity"][0] - 1.0) < 0.3 and abs(last["velocity"][1] + 0.5) < 0.3


@pytest.mark.parametrize(("args", "words"), [
    (["echo", "--connect", "127.0.0.1:7447"], "is not of the form <protocol>/<address>"),
    (["publish", "--listen", "nowhere"], "is not of the form <protocol>/<address>"),
    (["echo", "--prefix", "a/*"], "prefix 'a/*'"),
])
def test_bad_settings_exit_2_with_the_reason(args, words, capsys):
    assert main(["-q", "tracks", *args]) == 2
    assert words in capsys.readouterr().err


def test_publish_circle_in_process(zenoh_endpoint):
    """`tracks publish --motion circle` (run in this process through the dispatcher): the
    received positions lie on the circle within 4 sigma of the noise, velocities tangent
    with speed r w."""
    import numpy as np

    from apf_mav.io.codec import decode
    from apf_mav.io.zenoh_io import TrackSubscriber, key_obstacles

    with open_session(loopback_settings(connect=zenoh_endpoint)) as session, \
            TrackSubscriber(session, [key_obstacles("apf")], capacity=64) as sub:
        rc = main(["-q", "tracks", "publish", "--listen", zenoh_endpoint, "--motion", "circle",
                   "--center", "10", "-5", "-2", "--radius-m", "4", "--angular-rate", "0.8",
                   "--noise-std", "0.01", "--send-velocity", "--rate-hz", "100",
                   "--count", "30", "--wait-matched", "60", "--id", "c1"])
        assert rc == 0
        got = []
        deadline = time.monotonic() + 20.0
        while len(got) < 30 and time.monotonic() < deadline:
            got += [d.measurement for _, p, r in sub.drain() for d in decode(p, r)]
            time.sleep(0.01)
    assert len(got) == 30 and all(m is not None for m in got)
    for m in got:
        rel = m.pos_ned_m - np.array([10.0, -5.0, -2.0])
        assert abs(np.hypot(rel[0], rel[1]) - 4.0) < 0.04 and abs(rel[2]) < 0.04
        assert np.linalg.norm(m.vel_ned_m_s) == pytest.approx(3.2)
        assert abs(np.dot(m.vel_ned_m_s[:2], rel[:2])) < 0.2  # tangent (noisy position)


def test_human_readable_lines():
    from apf_mav.estimation import EstimationConfig, TrackTable
    from apf_mav.io.codec import decode
    from apf_mav.io.tracks_cli import _echo_line, _estimate_line

    now = time.time()
    (ok,) = decode(encode_track("o1", "obstacle", [1, 2, 3], velocity=[0.5, 0, 0], stamp=now),
                   now)
    (bad,) = decode(b"[1]", now)
    assert _echo_line("apf/world/obstacles/o1", ok, as_json=False) == (
        f"apf/world/obstacles/o1  accepted  o1 (obstacle) stamp={now:.3f} "
        "pos=[1.000, 2.000, 3.000] vel=[0.500, 0.000, 0.000]")
    assert _echo_line("k", bad, as_json=False) == "k  REJECTED  expected a JSON object, got array"
    table = TrackTable(EstimationConfig(ndim=2))
    table.ingest(ok.measurement, now)
    (e,) = table.estimates(now)
    assert _estimate_line(e, as_json=False).startswith(
        "estimate  o1 (obstacle, tentative) pos=[1.000, 2.000, 3.000] vel=[0.500, 0.000, 0.000]")


def test_echo_by_default_shows_track_keys_not_status(zenoh_endpoint):
    """Without a key expression, echo listens to the track keys (goal, world obstacles,
    fleet states) and not to companions' status messages on the same prefix."""
    echo = _start(["echo", "--listen", zenoh_endpoint, "--json", "--count", "3"])
    try:
        with open_session(loopback_settings(connect=zenoh_endpoint)) as session, \
                TrackPublisher(session, "apf/uav1/status", block=True) as status_pub, \
                TrackPublisher(session, key_goal("apf", "uav1"), block=True) as goal_pub, \
                TrackPublisher(session, key_obstacle("apf", "o1"), block=True) as obs_pub, \
                TrackPublisher(session, "apf/fleet/uav2/state", block=True) as fleet_pub:
            for pub in (goal_pub, obs_pub, fleet_pub):
                assert pub.wait_matched(60.0), "echo never subscribed"
            now = time.time()
            status_pub.put(b'{"schema": "apf-mav/status/1", "state": "READY"}')
            goal_pub.put(encode_track("g", "goal", [9, 9, 0], stamp=now))
            obs_pub.put(encode_track("o1", "obstacle", [1, 2, 0], stamp=now))
            fleet_pub.put(encode_track("uav2", "obstacle", [5, 5, -3], stamp=now))
            out, err = _finish(echo, 60.0)
    finally:
        _stop(echo)
    assert echo.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert sorted(line["key"] for line in lines) == [
        "apf/fleet/uav2/state", "apf/uav1/goal", "apf/world/obstacles/o1"]
    assert all(line["accepted"] for line in lines)


@pytest.mark.parametrize("altitude_ref", ["amsl", "relative_home"])
def test_publish_global_tracks_in_process(zenoh_endpoint, altitude_ref):
    """`tracks publish --global LAT LON ALT`: v2 global tracks of the local motion around
    that point; a receiver whose origin is that point places each sample where the local
    motion was at its stamp (to a micrometre), with the motion's velocity."""
    import numpy as np

    from apf_mav.io.codec import decode
    from apf_mav.io.globaltrack import GeoFrame, GeoOrigin
    from apf_mav.io.zenoh_io import TrackSubscriber, key_obstacles

    home = (47.397742, 8.545594, 488.0)
    frame = GeoFrame(GeoOrigin(*home), home_alt_amsl_m=home[2])
    epoch = time.time()
    with open_session(loopback_settings(connect=zenoh_endpoint)) as session, \
            TrackSubscriber(session, [key_obstacles("apf")], capacity=64) as sub:
        rc = main(["-q", "tracks", "publish", "--listen", zenoh_endpoint, "--global",
                   *map(str, home), "--altitude-ref", altitude_ref, "--position", "30",
                   "-20", "-5", "--velocity", "1", "2", "0", "--send-velocity",
                   "--epoch", repr(epoch), "--rate-hz", "100", "--count", "10",
                   "--wait-matched", "60", "--id", "g1"])
        assert rc == 0
        got, raw = [], []
        deadline = time.monotonic() + 20.0
        while len(got) < 10 and time.monotonic() < deadline:
            for _, p, r in sub.drain():
                raw.append(json.loads(p))
                got += [d.measurement for d in decode(p, r, geo=frame)]
            time.sleep(0.01)
    assert len(got) == 10 and all(m is not None and m.from_global for m in got)
    assert all(o["schema"] == "apf-mav/track/2" and o["altitude_ref"] == altitude_ref
               for o in raw)
    for m in got:
        t = m.stamp_s - epoch
        np.testing.assert_allclose(m.pos_ned_m, [30.0 + t, -20.0 + 2.0 * t, -5.0], atol=1e-6)
        np.testing.assert_allclose(m.vel_ned_m_s, [1.0, 2.0, 0.0], atol=1e-9)
