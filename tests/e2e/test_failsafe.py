"""Failsafes of the companion, each timed: a real ``apf-mav run`` process flying the mock
PX4 multicopter over real MAVLink/UDP, its goal published over real Zenoh by the test.

Between the companion and the autopilot sits :class:`MavlinkTap`, a small UDP relay that
timestamps every MAVLink message in both directions, so the tests see exactly when the
last setpoint left the companion and when the autopilot's heartbeat showed a new mode. A
second ground-station client (pymavlink) talks to the autopilot's GCS link.
"""

from __future__ import annotations

import json
import math
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from conftest import free_port, free_udp_port
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from apf_mav.demo.configs import to_toml
from apf_mav.io.codec import encode_track
from apf_mav.io.mavlink.protocol import PX4_MODES
from apf_mav.io.zenoh_io import (
    TrackPublisher,
    TrackSubscriber,
    key_goal,
    key_status,
    loopback_settings,
    open_session,
)
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

RATE_HZ = 20.0
PERIOD_S = 1.0 / RATE_HZ
GOAL_STALE_S = 0.6
TELEMETRY_STALE_S = 0.4
BRAKE_S = 0.5
# Timing margin for a loaded 2-core machine (scheduling jitter of two processes).
SLACK_S = 0.08
# The status's state_since is wall time rebuilt from the companion's monotonic clock when
# the status is sent, and the tap stamps a packet just before forwarding it: the two
# clocks agree to a few milliseconds, so a lower bound gets this much grace.
CLOCK_S = 0.005


class MavlinkTap:
    """UDP relay companion <-> autopilot recording (time.time(), message) both ways."""

    def __init__(self, companion_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        self.companion = ("127.0.0.1", companion_port)
        self.autopilot: tuple[str, int] | None = None
        self.from_companion: list[tuple[float, Any]] = []
        self.from_autopilot: list[tuple[float, Any]] = []
        self._parsers = {True: mavlink.MAVLink(None), False: mavlink.MAVLink(None)}
        for p in self._parsers.values():
            p.robust_parsing = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not select.select([self.sock], [], [], 0.05)[0]:
                continue
            data, addr = self.sock.recvfrom(4096)
            now = time.time()
            upstream = addr == self.companion
            if upstream:
                if self.autopilot is not None:
                    self.sock.sendto(data, self.autopilot)
            else:
                self.autopilot = addr
                self.sock.sendto(data, self.companion)
            msgs = self._parsers[upstream].parse_buffer(data) or []
            with self._lock:
                log = self.from_companion if upstream else self.from_autopilot
                log.extend((now, m) for m in msgs if m.get_type() != "BAD_DATA")

    def sent(self, kind: str, after: float = -math.inf) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.from_companion
                    if t > after and m.get_type() == kind]

    def received(self, kind: str, after: float = -math.inf) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.from_autopilot
                    if t > after and m.get_type() == kind]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class GoalPublisher:
    """Publishes a goal moving north at 1 m/s, 20 Hz, until stopped."""

    def __init__(self, session: Any, key: str) -> None:
        self.pub = TrackPublisher(session, key)
        self.last_stamp = 0.0
        self.t0 = time.time()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            now = time.time()
            x = 3.0 + 1.0 * (now - self.t0)
            self.pub.put(encode_track(id="goal", role="goal", position=[x, 0.0, -2.0],
                                      velocity=[1.0, 0.0, 0.0], stamp=now,
                                      position_std=0.05, velocity_std=0.05))
            self.last_stamp = now

    def stop(self) -> float:
        """Stop publishing; the stamp of the last goal sent."""
        self._stop.set()
        self._thread.join(2.0)
        return self.last_stamp

    def close(self) -> None:
        self.stop()
        self.pub.close()


class GoalProcess:
    """The goal published by a separate process (``apf-mav tracks publish``), which the
    test kills with SIGKILL; the test's own subscriber records the newest stamp seen."""

    def __init__(self, session: Any, zenoh_port: int, companion_port: int) -> None:
        self.sub = TrackSubscriber(session, [key_goal("apf", "uav1")], 256)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "apf_mav", "tracks", "publish", "--role", "goal",
             "--id", "goal", "--vehicle", "uav1", "--position", "3", "0", "-2",
             "--velocity", "1", "0", "0", "--send-velocity", "--rate-hz", "20",
             "--noise-std", "0.02", "--connect", f"tcp/127.0.0.1:{zenoh_port}",
             "--connect", f"tcp/127.0.0.1:{companion_port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.last_stamp = 0.0

    def _drain(self) -> None:
        for _, payload, _ in self.sub.drain():
            self.last_stamp = max(self.last_stamp, float(json.loads(payload)["stamp"]))

    def stop(self) -> float:
        """SIGKILL the publisher; the stamp of the last goal sample that reached us."""
        self.proc.kill()
        self.proc.wait(5.0)
        time.sleep(0.3)  # let anything already in flight arrive
        self._drain()
        return self.last_stamp

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5.0)
        self.sub.close()


@dataclass
class Flight:
    ap: MockAutopilot
    tap: MavlinkTap
    goal: GoalPublisher | GoalProcess | None
    proc: subprocess.Popen[bytes]
    gcs: Any
    statuses: list[dict[str, Any]] = field(default_factory=list)

    def wait_status(self, pred: Callable[[dict[str, Any]], bool],
                    timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for s in list(self.statuses):
                if pred(s):
                    return s
            time.sleep(0.02)
        last = self.statuses[-1] if self.statuses else None
        raise AssertionError(f"status condition not met in {timeout_s} s; last: {last}")

    def gcs_command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(1, 1, command, 0, *p)


def _companion_config(tmp: Path, mav_port: int, zenoh_port: int, listen_port: int,
                      backend: str) -> Path:
    cfg = {
        "vehicle": {"name": "uav1", "dialect": "px4", "type": "multicopter"},
        "mavlink": {"url": f"udpin://127.0.0.1:{mav_port}", "backend": backend},
        "zenoh": {"connect": [f"tcp/127.0.0.1:{zenoh_port}"],
                  "listen": [f"tcp/127.0.0.1:{listen_port}"]},
        "planner": {"max_speed_m_s": 3.0, "max_accel_m_s2": 3.0},
        "engage": {"mode": "auto", "takeoff_altitude_m": 2.0},
        "loop": {"rate_hz": RATE_HZ, "max_climb_m_s": 1.5},
        "failsafe": {"goal_stale_s": GOAL_STALE_S, "telemetry_stale_s": TELEMETRY_STALE_S,
                     "brake_s": BRAKE_S},
        "status": {"rate_hz": 10.0, "fleet_publish": False},
    }
    path = tmp / "companion.toml"
    path.write_text(to_toml(cfg) + "\n")
    return path


@pytest.fixture
def backend() -> str:
    return "pymavlink"


@pytest.fixture
def goal_source() -> str:
    return "thread"


@pytest.fixture
def flight(tmp_path: Path, backend: str, goal_source: str) -> Iterator[Flight]:
    zport, lport, cport, gport = free_port(), free_port(), free_udp_port(), free_udp_port()
    with open_session(loopback_settings(listen=str(zport))) as session:
        tap = MavlinkTap(cport)
        ap = MockAutopilot(AutopilotConfig(
            dialect="px4", vehicle="multicopter",
            links=[f"udpout://127.0.0.1:{tap.port}", f"udpout://127.0.0.1:{gport}"])).start()
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", source_system=255,
                                         source_component=190)
        assert gcs.wait_heartbeat(timeout=10), "no heartbeat on the ground-station link"
        goal: GoalPublisher | GoalProcess | None = None
        if goal_source == "thread":
            goal = GoalPublisher(session, key_goal("apf", "uav1"))
        statuses: list[dict[str, Any]] = []
        sub = TrackSubscriber(session, [key_status("apf", "uav1")], 256)
        log = open(tmp_path / "companion.log", "wb")
        proc = subprocess.Popen(
            [sys.executable, "-m", "apf_mav", "run", "--config",
             str(_companion_config(tmp_path, cport, zport, lport, backend))],
            stdout=log, stderr=subprocess.STDOUT)
        stop = threading.Event()

        def collect() -> None:
            while not stop.wait(0.02):
                statuses.extend(json.loads(p) for _, p, _ in sub.drain())

        collector = threading.Thread(target=collect, daemon=True)
        collector.start()
        f = Flight(ap, tap, goal, proc, gcs, statuses)
        try:
            if goal is None:  # the publisher process meets the companion's own endpoint
                f.wait_status(lambda s: True, 30.0)
                f.goal = goal = GoalProcess(session, zport, lport)
            f.wait_status(lambda s: s["state"] == "ENGAGED", 60.0)
            yield f
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
            stop.set()
            collector.join(2)
            sub.close()
            if f.goal is not None:
                f.goal.close()
            gcs.close()
            ap.stop()
            tap.close()
            log.close()


def _speed(v: Any) -> float:
    return math.sqrt(v.vx ** 2 + v.vy ** 2 + v.vz ** 2)


def _assert_braked(flight: Flight, brake_s: float, hold_s: float) -> None:
    """Zero velocity setpoints from the brake tick until the hold mode is seen, and none
    once the vehicle holds."""
    during = [m for t, m in flight.tap.sent("SET_POSITION_TARGET_LOCAL_NED", after=brake_s)
              if t < hold_s]
    assert len(during) >= int(BRAKE_S * RATE_HZ) - 2
    # [0] may be the last field setpoint, stamped by the tap just after the brake tick began
    assert all(_speed(m) == 0.0 for m in during[1:])
    assert flight.tap.sent("SET_POSITION_TARGET_LOCAL_NED", after=hold_s + SLACK_S) == []


@pytest.mark.parametrize("goal_source", ["process"])
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_goal_publisher_killed_brakes_within_timeout_plus_one_tick(flight: Flight) -> None:
    flight.wait_status(lambda s: s["state"] == "ENGAGED"
                       and (s["velocity_ned_m_s"] or [0])[0] > 0.5, 20.0)
    assert flight.goal is not None
    last_stamp = flight.goal.stop()
    brake = flight.wait_status(lambda s: s["state"] == "BRAKE", 5.0)
    delay = brake["state_since"] - last_stamp
    assert brake["failsafe_reason"] == "goal_stale"
    print(f"goal stale: brake {delay:.3f} s after the last goal stamp (timeout {GOAL_STALE_S})")
    assert GOAL_STALE_S - CLOCK_S <= delay <= GOAL_STALE_S + PERIOD_S + SLACK_S, delay
    hold = flight.wait_status(lambda s: s["state"] == "HOLD", BRAKE_S + 4.0)
    assert hold["mode"] == "LOITER" and flight.ap.truth().mode == "LOITER"
    assert hold["state_since"] - brake["state_since"] >= BRAKE_S - 0.01
    _assert_braked(flight, brake["state_since"], hold["state_since"])


def test_telemetry_stopped_brakes(flight: Flight) -> None:
    # the ground station switches LOCAL_POSITION_NED off (interval -1)
    flight.gcs_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
    brake = flight.wait_status(lambda s: s["state"] == "BRAKE", 5.0)
    assert brake["failsafe_reason"] == "telemetry_stale"
    last_pos = max(t for t, _ in flight.tap.received("LOCAL_POSITION_NED"))
    delay = brake["state_since"] - last_pos
    print(f"telemetry stale: brake {delay:.3f} s after the last LOCAL_POSITION_NED "
          f"(timeout {TELEMETRY_STALE_S})")
    assert TELEMETRY_STALE_S - CLOCK_S <= delay <= TELEMETRY_STALE_S + PERIOD_S + SLACK_S, delay
    hold = flight.wait_status(lambda s: s["state"] == "HOLD", BRAKE_S + 4.0)
    assert flight.ap.truth().mode == "LOITER"
    _assert_braked(flight, brake["state_since"], hold["state_since"])


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_mode_changed_by_ground_station_is_never_taken_back(flight: Flight) -> None:
    t_cmd = time.time()
    flight.gcs_command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0)  # POSCTL
    posctl = PX4_MODES["POSCTL"]
    deadline = time.monotonic() + 5.0
    seen: list[float] = []
    while not seen and time.monotonic() < deadline:
        seen = [t for t, m in flight.tap.received("HEARTBEAT", after=t_cmd)
                if m.custom_mode == posctl]
        time.sleep(0.01)
    assert seen, "the autopilot never showed POSCTL"
    t_seen = seen[0]
    pre = flight.wait_status(lambda s: s["state"] == "PREEMPTED", 3.0)
    assert pre["failsafe_reason"] == "mode_changed:POSCTL"
    time.sleep(3.0)  # ample time for a companion that would fight back
    last_sp = max(t for t, _ in flight.tap.sent("SET_POSITION_TARGET_LOCAL_NED"))
    print(f"mode change: last setpoint {last_sp - t_seen:+.3f} s after the POSCTL heartbeat")
    late = flight.tap.sent("SET_POSITION_TARGET_LOCAL_NED", after=t_seen + PERIOD_S + SLACK_S)
    assert late == [], f"{len(late)} setpoints after the mode change was seen"
    commands = [m for _, m in flight.tap.sent("COMMAND_LONG", after=t_seen)]
    assert commands == [], [m.command for m in commands]
    assert flight.ap.truth().mode == "POSCTL"
    assert flight.statuses[-1]["state"] == "PREEMPTED"


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_sigterm_holds_and_exits_within_two_seconds(flight: Flight) -> None:
    t_sig = time.monotonic()
    flight.proc.send_signal(signal.SIGTERM)
    code = flight.proc.wait(5.0)
    elapsed = time.monotonic() - t_sig
    print(f"SIGTERM: exited {elapsed:.3f} s after the signal, mode {flight.ap.truth().mode}")
    assert code == 0
    assert elapsed < 2.0, elapsed
    assert flight.ap.truth().mode == "LOITER"


def test_sigkill_lets_the_autopilot_offboard_failsafe_fire(flight: Flight) -> None:
    loss_t = flight.ap.params.get("COM_OF_LOSS_T")
    t_kill = flight.ap.now_s()
    flight.proc.kill()
    flight.proc.wait(5.0)
    deadline = time.monotonic() + loss_t + 5.0
    events: list[tuple[float, str, str]] = []
    while not events and time.monotonic() < deadline:
        events = [e for e in flight.ap.failsafe_events() if e[1] == "offboard_loss"]
        time.sleep(0.02)
    assert events, "the offboard-loss failsafe did not fire"
    t_event, _, mode_after = events[0]
    print(f"SIGKILL: offboard-loss failsafe {t_event - t_kill:.3f} s after the kill "
          f"(COM_OF_LOSS_T {loss_t}), mode after {mode_after}")
    assert loss_t - PERIOD_S <= t_event - t_kill <= loss_t + 0.3
    assert mode_after != "OFFBOARD" and flight.ap.truth().mode == mode_after


def test_second_sigint_forces_exit(flight: Flight) -> None:
    t_sig = time.monotonic()
    flight.proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    flight.proc.send_signal(signal.SIGINT)  # a second Ctrl-C: no waiting for the hold
    code = flight.proc.wait(5.0)
    elapsed = time.monotonic() - t_sig
    print(f"double SIGINT: exited {elapsed:.3f} s after the first signal, status {code}")
    assert elapsed < 1.0, elapsed
    assert code == 130
    # on the way out it still asked for the hold mode (it owned the vehicle)
    deadline = time.monotonic() + 3.0
    while flight.ap.truth().mode != "LOITER" and time.monotonic() < deadline:
        time.sleep(0.02)
    assert flight.ap.truth().mode == "LOITER"
