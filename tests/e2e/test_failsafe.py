"""Failsafes of the companion that need real processes, each timed: a real ``apf-mav run``
process flying the mock PX4 multicopter over real MAVLink/UDP, its goal published over
real Zenoh by the test (or by a separate process the test kills).

What the tick decides (the failsafe timings exact to the tick, the engage sequences, a
mode change never taken back, telemetry loss) is checked offline through the daemon's own
loop in ``tests/unit/test_failsafe_offline.py``; here stay the contracts of the process:
signals (SIGTERM, a second SIGINT, SIGKILL and the autopilot's own offboard-loss
failsafe), a goal publisher killed, and the MAVSDK backend (which re-sends setpoints by
itself) letting go of a preempted vehicle.

Between the companion and the autopilot sits :class:`MavlinkTap`, a small UDP relay that
timestamps every MAVLink message in both directions, so the tests see exactly when the
last setpoint left the companion and when the autopilot's heartbeat showed a new mode. A
second ground-station client (pymavlink) talks to the autopilot's GCS link. Every wait is
on a condition (a status, a message through the tap, the companion's own tick count),
never a fixed sleep, so a busy machine only makes the tests slower.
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
from waiting import Feed

from apf_mav.demo.configs import to_toml
from apf_mav.io.encode import encode_track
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
        self.from_companion: Feed[tuple[float, Any]] = Feed()
        self.from_autopilot: Feed[tuple[float, Any]] = Feed()
        self._parsers = {True: mavlink.MAVLink(None), False: mavlink.MAVLink(None)}
        for p in self._parsers.values():
            p.robust_parsing = True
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
            log = self.from_companion if upstream else self.from_autopilot
            log.extend([(now, m) for m in msgs if m.get_type() != "BAD_DATA"])

    def sent(self, kind: str, after: float = -math.inf) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.from_companion.items()
                if t > after and m.get_type() == kind]

    def received(self, kind: str, after: float = -math.inf) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.from_autopilot.items()
                if t > after and m.get_type() == kind]

    def wait_mode(self, custom_mode: int, after: float, timeout_s: float) -> float:
        """The tap's time of the first autopilot HEARTBEAT after ``after`` showing
        ``custom_mode``."""
        t, _ = self.from_autopilot.wait_for(
            lambda tm: tm[0] > after and tm[1].get_type() == "HEARTBEAT"
            and tm[1].custom_mode == custom_mode, timeout_s, f"heartbeat in mode {custom_mode}")
        return float(t)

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
        self.sub = TrackSubscriber(session, [key_goal("apf", "uav1")], 4096)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "apf_mav", "tracks", "publish", "--role", "goal",
             "--id", "goal", "--vehicle", "uav1", "--position", "3", "0", "-2",
             "--velocity", "1", "0", "0", "--send-velocity", "--rate-hz", "20",
             "--noise-std", "0.02", "--connect", f"tcp/127.0.0.1:{zenoh_port}",
             "--connect", f"tcp/127.0.0.1:{companion_port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.last_stamp = 0.0

    def newest_stamp(self) -> float:
        """The stamp of the newest goal sample that reached the test so far."""
        for _, payload, _ in self.sub.drain():
            self.last_stamp = max(self.last_stamp, float(json.loads(payload)["stamp"]))
        return self.last_stamp

    def stop(self) -> None:
        """SIGKILL the publisher (ask :meth:`newest_stamp` once the companion braked: by
        then every sample it sent has reached both subscribers)."""
        self.proc.kill()
        self.proc.wait(5.0)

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
    statuses: Feed[dict[str, Any]] = field(default_factory=Feed)

    def wait_status(self, pred: Callable[[dict[str, Any]], bool],
                    timeout_s: float, after: int = 0) -> dict[str, Any]:
        return self.statuses.wait_for(pred, timeout_s, "companion status", after)

    def wait_ticks(self, ticks: int, timeout_s: float) -> dict[str, Any]:
        """A status from at least ``ticks`` loop ticks after the latest one seen."""
        last = self.statuses.last()
        base = last["loop"]["ticks"] if last else 0
        return self.wait_status(lambda s: s["loop"]["ticks"] >= base + ticks, timeout_s)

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
        "planner": {"vehicle": {"max_speed_m_s": 3.0, "max_accel_m_s2": 3.0}},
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
        statuses: Feed[dict[str, Any]] = Feed()
        sub = session.declare_subscriber(  # the callback only appends: never blocks Zenoh
            key_status("apf", "uav1"), lambda sample: statuses.put(
                json.loads(sample.payload.to_bytes())))
        log = open(tmp_path / "companion.log", "wb")
        proc = subprocess.Popen(
            [sys.executable, "-m", "apf_mav", "run", "--config",
             str(_companion_config(tmp_path, cport, zport, lport, backend))],
            stdout=log, stderr=subprocess.STDOUT)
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
            sub.undeclare()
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
def test_goal_publisher_killed_brakes_within_timeout_plus_one_tick(flight: Flight) -> None:
    flight.wait_status(lambda s: s["state"] == "ENGAGED"
                       and (s["velocity_ned_m_s"] or [0])[0] > 0.5, 20.0)
    goal = flight.goal
    assert isinstance(goal, GoalProcess)
    goal.stop()
    brake = flight.wait_status(lambda s: s["state"] == "BRAKE", 10.0)
    last_stamp = goal.newest_stamp()
    delay = brake["state_since"] - last_stamp
    assert brake["failsafe_reason"] == "goal_stale"
    print(f"goal stale: brake {delay:.3f} s after the last goal stamp (timeout {GOAL_STALE_S})")
    assert GOAL_STALE_S - CLOCK_S <= delay <= GOAL_STALE_S + PERIOD_S + SLACK_S, delay
    hold = flight.wait_status(lambda s: s["state"] == "HOLD", BRAKE_S + 10.0)
    assert hold["mode"] == "LOITER" and flight.ap.truth().mode == "LOITER"
    assert hold["state_since"] - brake["state_since"] >= BRAKE_S - 0.01
    _assert_braked(flight, brake["state_since"], hold["state_since"])


@pytest.mark.parametrize("backend", ["mavsdk"])
def test_mode_changed_by_ground_station_is_never_taken_back(flight: Flight) -> None:
    """With the MAVSDK backend, which re-sends the last setpoint by itself: the companion
    must stop that too, without a mode change of its own."""
    t_cmd = time.time()
    flight.gcs_command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0)  # POSCTL
    t_seen = flight.tap.wait_mode(PX4_MODES["POSCTL"], after=t_cmd, timeout_s=10.0)
    pre = flight.wait_status(lambda s: s["state"] == "PREEMPTED", 5.0)
    assert pre["failsafe_reason"] == "mode_changed:POSCTL"
    # 3 s of the companion's own ticks: ample for a companion that would fight back
    later = flight.wait_ticks(int(3.0 * RATE_HZ), 30.0)
    assert later["state"] == "PREEMPTED"
    last_sp = max(t for t, _ in flight.tap.sent("SET_POSITION_TARGET_LOCAL_NED"))
    print(f"mode change: last setpoint {last_sp - t_seen:+.3f} s after the POSCTL heartbeat")
    late = flight.tap.sent("SET_POSITION_TARGET_LOCAL_NED", after=t_seen + PERIOD_S + SLACK_S)
    assert late == [], f"{len(late)} setpoints after the mode change was seen"
    commands = [m for _, m in flight.tap.sent("COMMAND_LONG", after=t_seen)]
    assert commands == [], [m.command for m in commands]
    assert flight.ap.truth().mode == "POSCTL"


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
    t_wall = time.time()
    flight.proc.kill()
    flight.proc.wait(5.0)
    # the failsafe leaves OFFBOARD (COM_OBL_RC_ACT 0: POSCTL); its heartbeat shows it
    flight.tap.wait_mode(PX4_MODES["POSCTL"], after=t_wall, timeout_s=loss_t + 10.0)
    events = [e for e in flight.ap.failsafe_events() if e[1] == "offboard_loss"]
    assert events, "the offboard-loss failsafe did not fire"
    t_event, _, mode_after = events[0]
    print(f"SIGKILL: offboard-loss failsafe {t_event - t_kill:.3f} s after the kill "
          f"(COM_OF_LOSS_T {loss_t}), mode after {mode_after}")
    assert loss_t - PERIOD_S <= t_event - t_kill <= loss_t + 0.3
    assert mode_after != "OFFBOARD" and flight.ap.truth().mode == mode_after


def test_second_sigint_forces_exit(flight: Flight) -> None:
    t_sig, t_wall = time.monotonic(), time.time()
    seen = len(flight.statuses)
    flight.proc.send_signal(signal.SIGINT)
    # the first one is being handled: the companion brakes for the shutdown
    flight.wait_status(lambda s: s["failsafe_reason"] == "shutdown", 5.0, after=seen)
    t_second = time.monotonic()
    flight.proc.send_signal(signal.SIGINT)  # a second Ctrl-C: no waiting for the hold
    code = flight.proc.wait(5.0)
    elapsed = time.monotonic() - t_second
    print(f"double SIGINT: exited {elapsed:.3f} s after the second signal "
          f"({t_second - t_sig:.3f} s after the first), status {code}")
    assert code == 130  # the forced path (a clean stop exits 0)
    assert elapsed < 1.0, elapsed
    # on the way out it still asked for the hold mode (it owned the vehicle)
    flight.tap.wait_mode(PX4_MODES["LOITER"], after=t_wall, timeout_s=5.0)
    assert flight.ap.truth().mode == "LOITER"
