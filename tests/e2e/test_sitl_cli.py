"""``apf-mav sitl --config FILE`` as a real process: autopilot(s) + world, over real
UDP (MAVLink) and real Zenoh (tcp/127.0.0.1, free ports, scouting off).

Shows: it starts, its autopilot heartbeats, its world publishes tracks the project's codec
accepts, SIGTERM (and SIGINT) end it cleanly within a bounded time with summary.json
written and exit status 0; a run that reaches its duration exits 0 by itself; two
vehicles in one process each get their own goal; a bad config is refused with its key.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import free_port, free_udp_port
from pymavlink import mavutil

from apf_mav.io.codec import decode
from apf_mav.io.zenoh_io import (
    TrackSubscriber,
    key_goal,
    key_obstacles,
    loopback_settings,
    open_session,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

START_TIMEOUT_S = 60.0     # a loaded 2-core machine: imports and session set-up
EXIT_BUDGET_S = 15.0       # SIGTERM -> exit: the process's own budget is 10 s

SUMMARY_FIELDS = {"scenario", "planner", "duration_s", "collisions", "min_clearance_m",
                  "captured", "time_to_capture_s", "final_position_error_m",
                  "final_velocity_error_m_s", "final_acceleration_error_m_s2",
                  "path_length_m", "max_speed_m_s"}

SCENARIO = """
name = "sitl_e2e"
ndim = 2
duration_s = {duration}
dt_s = 0.1
capture_radius_m = 0.5
capture_speed_m_s = 0.5
[robot]
position = [1.0, 2.0]
radius_m = 0.5
[goal]
motion = "constant_acceleration"
position = [10.0, 0.0]
velocity = [0.5, 0.0]
[[obstacles]]
id = "ball"
motion = "circle"
center = [5.0, 5.0]
radius_m = 2.0
angular_rate_rad_s = 0.3
shape = {{ type = "sphere", radius = 0.8 }}
{extra}
"""

TWO_VEHICLES = """
[[sitl.vehicles]]
name = "uav1"
start = [0.0, 0.0]
goal = { motion = "constant_acceleration", position = [20.0, 0.0], velocity = [0.3, 0.0] }
[[sitl.vehicles]]
name = "uav2"
start = [0.0, 10.0]
goal = { motion = "constant_acceleration", position = [20.0, 10.0] }
"""


def write_config(tmp: Path, zenoh_port: int, mav_ports: list[int], duration: float = 120.0,
                 names: tuple[str, ...] = ("uav1",), extra_world: str = "") -> Path:
    extra = TWO_VEHICLES if len(names) > 1 else ""
    (tmp / "scenario.toml").write_text(SCENARIO.format(duration=duration, extra=extra))
    lines = [
        "[autopilot]", 'dialect = "px4"',
        f'links = ["udpout://127.0.0.1:{mav_ports[0]}"]',
        "[world]", f'scenario = "{tmp / "scenario.toml"}"', 'vehicle = "uav1"',
        "track_rate_hz = 20.0", "position_std_m = 0.05", "seed = 3",
        f'out_dir = "{tmp / "out"}"', extra_world,
        "[world.zenoh]", f'listen = ["tcp/127.0.0.1:{zenoh_port}"]',
        "multicast_scouting = false",
        "[monitor]", "log_interval_s = 0.5",
    ]
    if len(names) > 1:
        for i, (name, port) in enumerate(zip(names, mav_ports, strict=True)):
            lines += ["[[vehicles]]", f'name = "{name}"',
                      f'autopilot = {{ system_id = {i + 1}, '
                      f'links = ["udpout://127.0.0.1:{port}"] }}']
    path = tmp / "sitl.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


class SitlProcess:
    """``python -m apf_mav sitl --config FILE`` with its output in files."""

    def __init__(self, config: Path, tmp: Path, *args: str) -> None:
        self.log = tmp / "sitl.log"
        self.out = tmp / "sitl.out"
        with self.log.open("wb") as err, self.out.open("wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "apf_mav", "sitl", "--config", str(config), *args],
                stdout=out, stderr=err, cwd=tmp, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def text(self) -> str:
        return self.log.read_text(errors="replace") + self.out.read_text(errors="replace")

    def wait_exit(self, timeout_s: float) -> tuple[int, float]:
        t = time.monotonic()
        rc = self.proc.wait(timeout_s)
        return rc, time.monotonic() - t

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture
def ports() -> tuple[int, list[int]]:
    return free_port(), [free_udp_port(), free_udp_port()]


def wait_heartbeat(port: int, proc: SitlProcess, sysid: int = 1) -> None:
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
    try:
        end = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < end:
            assert proc.proc.poll() is None, proc.text()
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcSystem() == sysid:
                return
        raise AssertionError(f"no HEARTBEAT from sysid {sysid}:\n{proc.text()}")
    finally:
        conn.close()


def wait_tracks(zenoh_port: int, proc: SitlProcess, vehicles: tuple[str, ...]) -> set[str]:
    """Connect a subscriber to the sitl process; return the keys seen with valid tracks."""
    want = {key_goal("apf", v) for v in vehicles} | {"apf/world/obstacles/ball"}
    seen: set[str] = set()
    with open_session(loopback_settings(connect=zenoh_port)) as session, TrackSubscriber(
            session, [key_goal("apf", v) for v in vehicles] + [key_obstacles("apf")]) as sub:
        end = time.monotonic() + START_TIMEOUT_S
        while seen != want:
            assert time.monotonic() < end, f"tracks seen {seen}, want {want}:\n{proc.text()}"
            assert proc.proc.poll() is None, proc.text()
            for key, payload, recv in sub.drain():
                decoded = decode(payload, recv, source_key=key)
                assert all(d.accepted for d in decoded), [d.reason for d in decoded]
                seen.add(key)
            time.sleep(0.02)  # the subscriber's polling period
    return seen


@pytest.fixture
def sitl_runs() -> Iterator[list[SitlProcess]]:
    procs: list[SitlProcess] = []
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_sitl_runs_publishes_and_stops_cleanly_on_signal(
        tmp_path: Path, ports: tuple[int, list[int]], sitl_runs: list[SitlProcess],
        sig: signal.Signals) -> None:
    zport, mports = ports
    proc = SitlProcess(write_config(tmp_path, zport, mports), tmp_path)
    sitl_runs.append(proc)
    wait_heartbeat(mports[0], proc)
    wait_tracks(zport, proc, ("uav1",))
    proc.proc.send_signal(sig)
    rc, took = proc.wait_exit(EXIT_BUDGET_S)
    print(f"{sig.name} -> exit {rc} after {took:.2f} s")
    assert rc == 0, proc.text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert set(summary) == SUMMARY_FIELDS
    assert summary["scenario"] == "sitl_e2e" and summary["planner"] == "yin2009"
    assert summary["collisions"] == 0 and summary["captured"] is False
    # The vehicle sat at its scenario start (1, 2): the goal is hypot(9, 2) away at t = 0.
    rows = (tmp_path / "out" / "trajectory.csv").read_text().splitlines()
    first = dict(zip(rows[0].split(","), rows[1].split(","), strict=True))
    assert (float(first["robot_x"]), float(first["robot_y"])) == pytest.approx((1.0, 2.0))
    assert "signal received" in proc.text()


def test_sitl_runs_past_the_scenario_end_until_stopped(
        tmp_path: Path, ports: tuple[int, list[int]], sitl_runs: list[SitlProcess]) -> None:
    """No --duration: like PX4's SITL it keeps running after the scenario's 1 s; the
    world holds the tracks at their final state (zero velocity) and the autopilot keeps
    heartbeating, until SIGINT."""
    zport, mports = ports
    proc = SitlProcess(write_config(tmp_path, zport, mports, duration=1.0), tmp_path)
    sitl_runs.append(proc)
    wait_heartbeat(mports[0], proc)
    end = time.monotonic() + START_TIMEOUT_S
    while "scenario sitl_e2e complete" not in proc.text():
        assert time.monotonic() < end and proc.proc.poll() is None, proc.text()
        time.sleep(0.1)  # polling the log file
    held = []
    with open_session(loopback_settings(connect=zport)) as session, TrackSubscriber(
            session, [key_goal("apf", "uav1")]) as sub:
        end = time.monotonic() + START_TIMEOUT_S
        while len(held) < 5:
            assert time.monotonic() < end and proc.proc.poll() is None, proc.text()
            for key, payload, recv in sub.drain():
                held += [d.measurement for d in decode(payload, recv, source_key=key)
                         if d.measurement is not None]
            time.sleep(0.02)  # the subscriber's polling period
    # the goal's state at t = 1 s: position (10, 0) + (0.5, 0) * 1 s, velocity zero
    for m in held:
        assert m.pos_ned_m[:2] == pytest.approx((10.5, 0.0), abs=0.3)  # 0.05 m noise
        assert m.vel_ned_m_s[:2] == pytest.approx((0.0, 0.0), abs=0.3)
    wait_heartbeat(mports[0], proc)  # the autopilot is still there
    assert proc.proc.poll() is None
    proc.proc.send_signal(signal.SIGINT)
    rc, _ = proc.wait_exit(EXIT_BUDGET_S)
    assert rc == 0, proc.text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["duration_s"] == pytest.approx(1.0, abs=0.1)  # the referee's run


def test_sitl_ends_by_itself_at_the_duration_with_two_vehicles(
        tmp_path: Path, ports: tuple[int, list[int]], sitl_runs: list[SitlProcess]) -> None:
    zport, mports = ports
    cfg = write_config(tmp_path, zport, mports, duration=120.0, names=("uav1", "uav2"),
                       extra_world='start_on = "key"')
    proc = SitlProcess(cfg, tmp_path, "--duration", "1.5", "--out", str(tmp_path / "res"))
    sitl_runs.append(proc)
    wait_heartbeat(mports[0], proc, sysid=1)
    wait_heartbeat(mports[1], proc, sysid=2)
    seen = wait_tracks(zport, proc, ("uav1", "uav2"))
    assert {"apf/uav1/goal", "apf/uav2/goal"} <= seen
    with open_session(loopback_settings(connect=zport)) as session:
        # start_on = "key": the held world starts on any sample on apf/world/start;
        # repeat until the process reports it (the peers may still be connecting).
        end = time.monotonic() + START_TIMEOUT_S
        while "scenario clock started" not in proc.text():
            assert time.monotonic() < end, proc.text()
            session.put("apf/world/start", b"go")
            time.sleep(0.2)
    rc, _ = proc.wait_exit(START_TIMEOUT_S)
    assert rc == 0, proc.text()
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert set(summary) == SUMMARY_FIELDS | {"vehicles"}
    assert set(summary["vehicles"]) == {"uav1", "uav2"}
    assert summary["duration_s"] >= 1.5
    # uav2 parked at its start (0, 10) with its goal fixed at (20, 10): 20 m away.
    assert summary["vehicles"]["uav2"]["final_position_error_m"] == pytest.approx(20.0, abs=0.05)
    for name in ("uav1", "uav2"):
        assert (tmp_path / "res" / f"trajectory_{name}.csv").exists()


def test_sitl_refuses_a_bad_config_naming_the_key(tmp_path: Path,
                                                  sitl_runs: list[SitlProcess]) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[world]\ntrack_rate_hz = -5\nsped = 1\n")
    proc = SitlProcess(cfg, tmp_path)
    sitl_runs.append(proc)
    rc, _ = proc.wait_exit(START_TIMEOUT_S)
    assert rc == 2
    text = proc.text()
    assert "world.track_rate_hz" in text and "world.sped" in text


def test_sitl_reports_a_zenoh_port_in_use(tmp_path: Path, ports: tuple[int, list[int]],
                                          sitl_runs: list[SitlProcess]) -> None:
    import socket

    zport, mports = ports
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", zport))
        busy.listen()
        proc = SitlProcess(write_config(tmp_path, zport, mports), tmp_path)
        sitl_runs.append(proc)
        rc, _ = proc.wait_exit(START_TIMEOUT_S)
    assert rc == 2
    assert "cannot start" in proc.text() and str(zport) in proc.text()
