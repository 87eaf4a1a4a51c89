"""The rig of the hostile-input suite: a real ``apf-mav run`` process flying the mock PX4
multicopter (50 Hz) over real MAVLink/UDP, with real Zenoh peers on 127.0.0.1 (ports free
at run time, scouting off).

Who is who:

- the **test's session** (plain tcp, listening; the daemon connects to it) plays the
  network: the goal publisher, perception, and every attacker. It is in no subject of
  the daemon's access control, so it may put tracks but not commands;
- the **operator's session** connects to the daemon's own listen endpoint and logs in as
  ``operator`` (user-password): the one subject ``[[commands.operators]]`` names;
- a :class:`MavlinkTap` relays companion <-> autopilot and stamps every message, so the
  tests see each setpoint the autopilot receives and can inject datagrams from the
  autopilot's own address (what an on-path attacker could).

Health, checked by :meth:`Rig.assert_healthy` over a window of the daemon's own ticks:
the process alive, every status ENGAGED, the setpoints reaching the autopilot at >= 45 Hz
with no gap over 100 ms (the tap's stamps; the mock's ``stats()`` counts them accepted).
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from conftest import free_port, free_udp_port
from pymavlink.dialects.v20 import common as mavlink
from waiting import Feed

from apf_mav.bench.startup import rss_mb as startup_rss_mb
from apf_mav.demo.configs import to_toml
from apf_mav.io.encode import encode_track
from apf_mav.io.zenoh_io import (
    TrackPublisher,
    ZenohSettings,
    key_goal,
    key_status,
    open_session,
)
from apf_mav.paths import shipped_config
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

RATE_HZ = 50.0
MIN_RATE_HZ = 45.0  # issue 12's health: >= 45 setpoints a second, no gap over 100 ms
MAX_GAP_S = 0.100
GOAL_NED = (4.0, 0.0, -2.0)
OPERATOR_PASSWORD = "pw-operator"
SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"


class MavlinkTap:
    """UDP relay companion <-> autopilot recording ``(time.monotonic(), message)`` both
    ways; :meth:`inject` sends bytes to the companion from the autopilot's side."""

    def __init__(self, companion_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        self.companion = ("127.0.0.1", companion_port)
        self.autopilot: tuple[str, int] | None = None
        self.from_companion: Feed[tuple[float, Any]] = Feed()
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not select.select([self.sock], [], [], 0.05)[0]:
                continue
            data, addr = self.sock.recvfrom(65535)
            now = time.monotonic()
            if addr == self.companion:
                if self.autopilot is not None:
                    self.sock.sendto(data, self.autopilot)
                msgs = self._parser.parse_buffer(data) or []
                self.from_companion.extend([(now, m) for m in msgs
                                            if m.get_type() != "BAD_DATA"])
            else:
                self.autopilot = addr
                with self._lock:
                    self.sock.sendto(data, self.companion)

    def inject(self, data: bytes) -> None:
        with self._lock:
            self.sock.sendto(data, self.companion)

    def setpoint_times(self, start: float, end: float) -> list[float]:
        return [t for t, m in self.from_companion.items()
                if start <= t <= end and m.get_type() == SETPOINT]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class GoalPublisher:
    """The legitimate goal: id ``goal`` at :data:`GOAL_NED`, 20 Hz, stamped now (by
    ``clock``, ``time.time`` by default)."""

    def __init__(self, session: Any, clock: Callable[[], float] = time.time) -> None:
        self.pub = TrackPublisher(session, key_goal("apf", "uav1"))
        self.clock = clock
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.pub.put(encode_track("goal", "goal", list(GOAL_NED), velocity=[0.0, 0.0, 0.0],
                                      stamp=self.clock(), position_std=0.05,
                                      velocity_std=0.05))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.pub.close()


@dataclass
class Window:
    """A span of the daemon's ticks (monotonic s on this machine)."""

    start: float
    end: float = math.inf
    statuses: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class Rig:
    proc: subprocess.Popen[bytes]
    ap: MockAutopilot
    tap: MavlinkTap
    session: Any          # the network: plain tcp, in no ACL subject
    operator: Any         # user "operator": may send commands
    statuses: Feed[dict[str, Any]]
    log_path: Path
    companion_port: int
    listen_endpoint: str

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        last = self.statuses.last()
        assert last is not None, "no status yet"
        return last

    def wait_status(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float = 20.0,
                    what: str = "companion status") -> dict[str, Any]:
        return self.statuses.wait_for(pred, timeout_s, what, after=max(0, len(
            self.statuses) - 1))

    def wait_ticks(self, ticks: int, timeout_s: float = 30.0) -> dict[str, Any]:
        base = self.status()["loop"]["ticks"]
        return self.wait_status(lambda s: s["loop"]["ticks"] >= base + ticks, timeout_s,
                                f"{ticks} more ticks")

    def counter(self, section: str, name: str) -> int:
        value = self.status()[section]
        return int((value or {}).get(name, 0))

    def wait_counter(self, section: str, name: str, at_least: int,
                     timeout_s: float = 20.0) -> dict[str, Any]:
        return self.wait_status(lambda s: int((s[section] or {}).get(name, 0)) >= at_least,
                                timeout_s, f"{section}.{name} >= {at_least}")

    # ------------------------------------------------------------------ health
    @contextmanager
    def window(self, min_ticks: int = int(2 * RATE_HZ)) -> Iterator[Window]:
        """A window of at least ``min_ticks`` of the daemon's ticks around the body."""
        w = Window(time.monotonic())
        first = len(self.statuses)
        yield w
        if self._ticks_since(first) < min_ticks:
            self.wait_ticks(min_ticks - self._ticks_since(first))
        w.end = time.monotonic()
        w.statuses = self.statuses.items()[first:]

    def _ticks_since(self, first: int) -> int:
        items = self.statuses.items()
        if len(items) <= first:
            return 0
        return int(items[-1]["loop"]["ticks"] - items[first]["loop"]["ticks"])

    def assert_healthy(self, w: Window) -> dict[str, float]:
        """Alive, ENGAGED throughout, setpoints at >= 45 Hz, no gap > 100 ms."""
        assert self.proc.poll() is None, f"the daemon exited {self.proc.returncode}: " \
            f"{self.log_path.read_text()[-2000:]}"
        states = {s["state"] for s in w.statuses}
        assert states == {"ENGAGED"}, (states, [s["failsafe_reason"] for s in w.statuses])
        times = self.tap.setpoint_times(w.start, w.end)
        span = w.end - w.start
        gaps = np.diff([w.start, *times, w.end])
        figures = {"rate_hz": len(times) / span, "max_gap_s": float(gaps.max()),
                   "span_s": span}
        print(f"setpoints at the autopilot: {figures['rate_hz']:.1f} Hz over {span:.2f} s, "
              f"largest gap {1000 * figures['max_gap_s']:.0f} ms")
        assert figures["rate_hz"] >= MIN_RATE_HZ, figures
        assert figures["max_gap_s"] <= MAX_GAP_S, figures
        assert self.ap.stats()["setpoints_rejected"] == 0, self.ap.stats()
        return figures

    def rss_mb(self) -> float:
        return rss_mb(self.proc.pid)

    def command_as_operator(self, payload: bytes) -> None:
        self.operator.put("apf/uav1/command", payload)


def daemon_config(tmp: Path, mav_port: int, zenoh_port: int, listen_port: int,
                  **extra: Any) -> Path:
    users = tmp / "users.txt"
    users.write_text(f"operator:{OPERATOR_PASSWORD}\n")
    cfg: dict[str, Any] = {
        "vehicle": {"name": "uav1", "dialect": "px4", "type": "multicopter"},
        "mavlink": {"url": f"udpin://127.0.0.1:{mav_port}"},
        "zenoh": {"connect": [f"tcp/127.0.0.1:{zenoh_port}"],
                  "listen": [f"tcp/127.0.0.1:{listen_port}"],
                  "auth": {"dictionary_file": str(users)}},
        "commands": {"operators": [{"usernames": ["operator"]}]},
        "planner": {"vehicle": {"max_speed_m_s": 3.0, "max_accel_m_s2": 3.0}},
        "engage": {"mode": "auto", "takeoff_altitude_m": 2.0},
        "loop": {"rate_hz": RATE_HZ, "max_climb_m_s": 1.5},
        "failsafe": {"goal_stale_s": 1.0, "telemetry_stale_s": 0.5, "brake_s": 0.5},
        "status": {"rate_hz": 10.0, "fleet_publish": False},
    }
    for section, values in extra.items():
        cfg[section] = {**cfg.get(section, {}), **values}
    path = tmp / "companion.toml"
    path.write_text(to_toml(cfg))
    return path


@contextmanager
def rig(tmp: Path, command: Sequence[str] | None = None,
        goal: Callable[[Any, MockAutopilot], Any] = lambda session, ap: GoalPublisher(session),
        **extra: Any) -> Iterator[Rig]:
    """The daemon (``apf-mav run``, or ``command + [config]``) engaged on its goal, which
    ``goal(session, autopilot)`` publishes (something with ``close()``; default a
    :class:`GoalPublisher`)."""
    zport, lport, cport = free_port(), free_port(), free_udp_port()
    listen = f"tcp/127.0.0.1:{lport}"
    network = ZenohSettings(listen=[f"tcp/127.0.0.1:{zport}"])
    with ExitStack() as stack:
        session = stack.enter_context(open_session(network))
        tap = MavlinkTap(cport)
        stack.callback(tap.close)
        ap = MockAutopilot(AutopilotConfig(dialect="px4", vehicle="multicopter",
                                           rate_hz=RATE_HZ,
                                           links=[f"udpout://127.0.0.1:{tap.port}"])).start()
        stack.callback(ap.stop)
        stack.callback(goal(session, ap).close)
        statuses: Feed[dict[str, Any]] = Feed()
        sub = session.declare_subscriber(  # the callback only appends: never blocks Zenoh
            key_status("apf", "uav1"), lambda s: statuses.put(json.loads(s.payload.to_bytes())))
        stack.callback(sub.undeclare)
        config = daemon_config(tmp, cport, zport, lport, **extra)
        log_path = tmp / "companion.log"
        log = stack.enter_context(log_path.open("wb"))
        argv = [*(command or [sys.executable, "-m", "apf_mav", "run", "--config"]),
                str(config)]
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
        stack.callback(_stop, proc)
        as_deployed(proc)
        statuses.wait_for(lambda s: True, 60.0, "a first status")
        operator = stack.enter_context(open_session(ZenohSettings(
            connect=[listen], auth={"user": "operator", "password": OPERATOR_PASSWORD})))
        r = Rig(proc, ap, tap, session, operator, statuses, log_path, cport, listen)
        r.wait_status(lambda s: s["state"] == "ENGAGED", 90.0, "ENGAGED")
        r.wait_status(lambda s: (s["distance_to_goal_m"] or 99.0) < 1.0, 60.0,
                      "the vehicle at its goal")
        yield r


# the shipped systemd unit's Nice= (apf_mav/data/config/apf-mav.service)
DEPLOYED_NICE = next(int(line.split("=", 1)[1]) for line in
                     shipped_config("apf-mav.service").read_text().splitlines()
                     if line.startswith("Nice="))


def as_deployed(proc: subprocess.Popen[bytes]) -> None:
    """Give the daemon the scheduling priority the shipped unit gives it, where this
    process may (root, or CAP_SYS_NICE; otherwise it keeps the default and says so): the
    rates measured here are those of the daemon as deployed, beside other work."""
    try:
        os.setpriority(os.PRIO_PROCESS, proc.pid, DEPLOYED_NICE)
    except PermissionError:
        print(f"could not set the daemon's nice to {DEPLOYED_NICE} (not permitted)")


def rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` in MB (its VmRSS)."""
    mb = startup_rss_mb(pid)
    assert mb is not None, f"no VmRSS for {pid}"
    return mb


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def udp_sockets(n: int) -> list[socket.socket]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    return socks


def heartbeat(custom_mode: int = 0, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        custom_mode, mavlink.MAV_STATE_ACTIVE).pack(mav))


def local_position(time_boot_ms: int, *xyz_vxyz: float) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(mav.local_position_ned_encode(time_boot_ms, *xyz_vxyz).pack(mav))

