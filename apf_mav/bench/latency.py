"""Latency, loop jitter and memory of the real daemon (``apf-mav run``).

Three real processes on loopback plus this one:

- the mock autopilot (``apf-mav sitl``; its world simulator isolated on a Zenoh prefix and
  endpoint nobody else uses, so it publishes nothing the daemon sees) sends its MAVLink to
  a **relay** in this process, which forwards every datagram both ways between it and the
  daemon and timestamps each SET_POSITION_TARGET_LOCAL_NED the daemon sends, on
  ``time.perf_counter`` as it arrives (the relay adds its forwarding time, well under a
  millisecond, to what the autopilot sees, not to what is measured);
- the daemon (``apf-mav run``, PX4 multicopter, 2-D, 50 Hz loop, ``engage.mode = auto``)
  engages (stream, OFFBOARD, arm, climb) and then follows the goal;
- this process publishes the goal track over Zenoh (20 Hz), and once the daemon reports
  ENGAGED, *markers*: every ``_PHASE_S`` the goal jumps from 20 m north of the origin to
  20 m south (and back) under a new track id, so the estimator starts a fresh track rather
  than gating the jump out (the phase length has a random 0-20 ms added, so markers
  fall on every phase of the tick). The field's force, and with it the setpoint's acceleration
  feed-forward ``afx``, flips sign on the first tick that uses the new goal. The latency of a
  marker is the arrival time of the first setpoint whose ``afx`` has the new sign minus the
  time just before the marker's first ``put`` (same clock, one process). A marker whose last
  setpoint before the jump did not have the old sign is not counted.

The daemon wakes on a new sample (``loop.wake_on_sample``, issue 13 item 4): a marker gets
an early tick between two deadlines, so its latency is Zenoh delivery plus one tick, not
the wait for the next deadline. Jitter: ``|d - 20 ms|`` (p50/p99, ms) for consecutive
deadline ticks' setpoints, the early ticks' setpoints between them set aside (and
counted). Memory: VmRSS of the daemon process from ``/proc/<pid>/status`` after the
markers. Then, on the same daemon, :mod:`apf_mav.bench.daemon_load` (ingest rate through
Zenoh, a flood) and, before it all, :mod:`apf_mav.bench.startup` (start to first
heartbeat, idle memory, imports).
"""

from __future__ import annotations

import contextlib
import json
import logging
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apf_mav.bench.report import percentiles
from apf_mav.bench.startup import rss_mb, run_startup

log = logging.getLogger(__name__)

VEHICLE = "bench"
RATE_HZ = 50.0
_PHASE_S = 0.5
_GOAL_OFFSET_M = 20.0
_PUBLISH_HZ = 20.0


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Relay:
    """UDP forwarder autopilot <-> daemon that timestamps the daemon's setpoints.

    ``listen_port``: where the autopilot sends; ``daemon_port``: the daemon's ``udpin``.
    ``setpoints``: (perf_counter s, afx, vx) per SET_POSITION_TARGET_LOCAL_NED.
    """

    listen_port: int
    daemon_port: int
    setpoints: list[tuple[float, float, float]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def __enter__(self) -> Relay:
        from pymavlink.dialects.v20 import common as mavlink2

        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self._ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ap.bind(("127.0.0.1", self.listen_port))
        self._dm = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._dm.bind(("127.0.0.1", 0))
        self._thread = threading.Thread(target=self._run, name="bench-relay", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._ap.close()
        self._dm.close()

    def _run(self) -> None:
        ap_addr: tuple[str, int] | None = None
        while not self._stop.is_set():
            ready, _, _ = select.select([self._ap, self._dm], [], [], 0.1)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self._ap:
                    ap_addr = addr
                    self._dm.sendto(data, ("127.0.0.1", self.daemon_port))
                    continue
                t = time.perf_counter()
                if ap_addr is not None:
                    self._ap.sendto(data, ap_addr)
                self._note(t, data)

    def _note(self, t: float, data: bytes) -> None:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink's parser raises plain Exception subclasses
            log.debug("relay: unparsable datagram: %s", exc)
            return
        for msg in msgs:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append((t, float(msg.afx), float(msg.vx)))


def _write_configs(tmp: Path, daemon_port: int, relay_port: int, zenoh_port: int,
                   world_port: int) -> tuple[Path, Path]:
    companion = tmp / "companion.toml"
    companion.write_text(f"""
[vehicle]
name = "{VEHICLE}"
dialect = "px4"
type = "multicopter"
ndim = 2
[mavlink]
url = "udpin://127.0.0.1:{daemon_port}"
[zenoh]
listen = ["tcp/127.0.0.1:{zenoh_port}"]
multicast_scouting = false
[planner]
model = "yin2009"
[planner.local_minimum]
enabled = false
[loop]
rate_hz = {RATE_HZ}
[engage]
mode = "auto"
[status]
rate_hz = 5.0
fleet_publish = false
fleet_subscribe = false
[estimation]
max_tracks = 2000
[goal]
# the markers jump 40 m under a new id every 0.5 s: let the goal gate pass them
max_jump_m = 100.0
[log]
dir = "{tmp / 'flightlogs'}"
""", encoding="utf-8")
    sitl = tmp / "sitl.toml"
    sitl.write_text(f"""
[autopilot]
dialect = "px4"
vehicle = "multicopter"
links = ["udpout://127.0.0.1:{relay_port}"]
[world]
scenario = "yin2009_fig12"
vehicle = "benchworld"
duration_s = 3600.0
status_rate_hz = 0.0
[world.zenoh]
prefix = "benchworld"
listen = ["tcp/127.0.0.1:{world_port}"]
multicast_scouting = false
[monitor]
trajectory = false
""", encoding="utf-8")
    return companion, sitl


@contextlib.contextmanager
def _process(argv: list[str], log_path: Path, stop_timeout_s: float) -> Iterator[Any]:
    with log_path.open("wb") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=stop_timeout_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5.0)


    return None


class _Goal:
    """Publishes the goal at ``_PUBLISH_HZ``; ``flip()`` starts a new marker phase."""

    def __init__(self, session: Any, key: str) -> None:
        from apf_mav.io.zenoh_io import TrackPublisher

        self._pub = TrackPublisher(session, key)
        self.side = 1.0
        self.ident = 0
        self.markers: list[tuple[float, float]] = []  # (perf_counter s, side)

    def close(self) -> None:
        self._pub.close()

    def put(self) -> float:
        from apf_mav.io.encode import encode_track

        payload = encode_track(id=f"mark{self.ident}", role="goal",
                               position=[self.side * _GOAL_OFFSET_M, 0.0, -5.0],
                               velocity=[0.0, 0.0, 0.0], stamp=time.time(),
                               position_std=0.05, velocity_std=0.05)
        t = time.perf_counter()
        self._pub.put(payload)
        return t

    def flip(self) -> None:
        self.side = -self.side
        self.ident += 1
        self.markers.append((self.put(), self.side))


def _wait_engaged(status_sub: Any, deadline: float, goal: _Goal,
                  procs: list[Any]) -> str | None:
    """Publish the goal until the daemon's status says ENGAGED; the last state seen."""
    state = None
    next_put = time.perf_counter()
    while time.perf_counter() < deadline:
        if any(p.poll() is not None for p in procs):
            return f"exited ({state})"
        if time.perf_counter() >= next_put:
            goal.put()
            next_put += 1.0 / _PUBLISH_HZ
        for _key, payload, _t in status_sub.drain():
            with contextlib.suppress(ValueError):
                state = json.loads(bytes(payload)).get("state", state)
        if state == "ENGAGED":
            return state
        time.sleep(0.005)
    return state


def _measure(goal: _Goal, seconds: float) -> None:
    """Publish and flip for ``seconds``; each phase lasts ``_PHASE_S`` plus a seeded random
    0-20 ms, so the markers fall on every phase of the daemon's 50 Hz tick."""
    import random

    rng = random.Random(2009)
    end = time.perf_counter() + seconds
    next_put = time.perf_counter()
    next_flip = time.perf_counter() + _PHASE_S
    while time.perf_counter() < end:
        now = time.perf_counter()
        if now >= next_flip:
            goal.flip()
            next_flip += _PHASE_S + rng.uniform(0.0, 1.0 / RATE_HZ)
            next_put = time.perf_counter() + 1.0 / _PUBLISH_HZ
        elif now >= next_put:
            goal.put()
            next_put += 1.0 / _PUBLISH_HZ
        time.sleep(0.001)


def marker_latencies(markers: list[tuple[float, float]],
                     setpoints: list[tuple[float, float, float]]) -> tuple[list[float], int]:
    """Seconds from each marker to the first setpoint with its sign; and the skipped count."""
    out: list[float] = []
    skipped = 0
    times = [s[0] for s in setpoints]
    import bisect

    for t_pub, side in markers:
        k = bisect.bisect_right(times, t_pub)
        if k == 0 or setpoints[k - 1][1] * side >= 0.0:
            skipped += 1
            continue
        hit = next((s[0] for s in setpoints[k:] if s[1] * side > 0.0), None)
        if hit is None:
            skipped += 1
            continue
        out.append(hit - t_pub)
    return out, skipped


def run_latency(quick: bool, notes: list[str]) -> dict[str, Any]:
    """The daemon's latency, jitter and RSS; nulls with a note if it cannot be measured."""
    null = {"p50": None, "p99": None}
    result: dict[str, Any] = {"latency_ms": dict(null), "jitter_ms": dict(null),
                              "rss_mb": None, "detail": {}}
    startup = run_startup(quick, notes)
    try:
        _run(quick, result)
    except (OSError, RuntimeError, ValueError, ImportError) as exc:
        log.warning("latency benchmark failed: %s", exc)
        notes.append(f"latency: not measured: {type(exc).__name__}: {exc}")
        result.update({"latency_ms": dict(null), "jitter_ms": dict(null), "rss_mb": None})
    result["detail"]["startup"] = startup
    return result


def _run(quick: bool, result: dict[str, Any]) -> None:
    from apf_mav.bench.daemon_load import run_load
    from apf_mav.io.zenoh_io import TrackSubscriber, key_goal, key_status, loopback_settings
    from apf_mav.io.zenoh_io import open_session as open_zenoh

    ports = (_free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_DGRAM),
             _free_port(socket.SOCK_STREAM), _free_port(socket.SOCK_STREAM))
    seconds = 6.0 if quick else 40.0
    with tempfile.TemporaryDirectory(prefix="apf-bench-") as tmp_s, \
            Relay(listen_port=ports[1], daemon_port=ports[0]) as relay:
        tmp = Path(tmp_s)
        companion_cfg, sitl_cfg = _write_configs(tmp, *ports)
        exe = [sys.executable, "-m", "apf_mav", "-q"]
        with _process([*exe, "sitl", "--config", str(sitl_cfg)], tmp / "sitl.log", 12.0) as ap, \
                _process([*exe, "run", "--config", str(companion_cfg)], tmp / "run.log",
                         5.0) as daemon:
            session = open_zenoh(loopback_settings(connect=str(ports[2])))
            try:
                goal = _Goal(session, key_goal("apf", VEHICLE))
                with TrackSubscriber(session, [key_status("apf", VEHICLE)], 64) as status:
                    state = _wait_engaged(status, time.perf_counter() + 90.0, goal,
                                          [ap, daemon])
                    if state != "ENGAGED":
                        tail = (tmp / "run.log").read_text(errors="replace")[-600:]
                        raise RuntimeError(f"the daemon did not engage within 90 s (last "
                                           f"state {state}); its log ends: {tail!r}")
                    first = len(relay.setpoints)
                    t_start = time.perf_counter()
                    _measure(goal, seconds)
                    result["rss_mb"] = rss_mb(daemon.pid)
                    last = len(relay.setpoints)
                    result["load"] = run_load(
                        goal.put, status, lambda: [t for t, _, _ in list(relay.setpoints)],
                        lambda: rss_mb(daemon.pid), f"tcp/127.0.0.1:{ports[2]}", quick)
                goal.close()
            finally:
                session.close()
        _summarise(relay.setpoints[first:last], goal.markers, t_start, result)


def grid_jitter(times: list[float], period_s: float,
                tolerance_s: float = 0.0025) -> tuple[list[float], int]:
    """``|d - period|`` between consecutive deadline ticks' setpoints, and how many
    setpoints lay between deadlines (early ticks, issue 13 item 4: a new sample's tick,
    never within the minimum spacing of a deadline). A setpoint within ``tolerance_s`` of
    one period after the last deadline's is that deadline's; one more than 1.5 periods
    after it starts the grid again (a deadline's setpoint not seen)."""
    if not times:
        return [], 0
    last, out, early = times[0], [], 0
    for t in times[1:]:
        d = t - last
        if abs(d - period_s) <= tolerance_s:
            out.append(abs(d - period_s))
            last = t
        elif d > 1.5 * period_s:
            last = t
        else:
            early += 1
    return out, early


def _summarise(setpoints: list[tuple[float, float, float]], markers: list[tuple[float, float]],
               t_start: float, result: dict[str, Any]) -> None:
    import numpy as np

    lat, skipped = marker_latencies(markers, setpoints)
    times = np.array([s[0] for s in setpoints if s[0] >= t_start])
    periods = np.diff(times)
    jitter, early = grid_jitter(times.tolist(), 1.0 / RATE_HZ)
    result["latency_ms"] = percentiles(lat, 1000.0)
    result["jitter_ms"] = percentiles(jitter, 1000.0)
    result["detail"] = {
        "markers": len(markers), "markers_measured": len(lat), "markers_skipped": skipped,
        "setpoints": len(times), "early_setpoints": early,
        "setpoint_rate_hz": float(len(periods) / max(float(np.sum(periods)), 1e-9)),
        "max_gap_ms": float(periods.max() * 1000.0) if periods.size else None,
        "latency_max_ms": float(max(lat) * 1000.0) if lat else None,
        "method": "goal jumps under a new track id; first setpoint whose afx flips sign",
        "jitter_method": "abs(period - 20 ms) between consecutive deadline ticks' setpoints "
                         "(the early ticks a new sample starts between them excluded)",
        "load": result.pop("load", {}),
    }
