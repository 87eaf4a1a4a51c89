"""The running daemon under load: ingest rate through Zenoh, and a flood (issue 13 item 6,
issue 12 item 7), for ``apf-mav bench``.

Run by :mod:`apf_mav.bench.latency` on its daemon once the latency markers are done (the
daemon ENGAGED on its goal, the mock autopilot behind the relay that timestamps every
setpoint). Each phase starts :mod:`apf_mav.bench.flood` as a process of its own,
connected to the daemon's Zenoh endpoint, and reads the daemon's status (its intake
counters, its loop's rate, overruns and early ticks):

- **ingest**: 1000 ids in batches of 50 tracks per sample (``{"tracks": [...]}``) at
  60,000 tracks/s offered: the tracks accepted into the table per second, the loop's
  overruns (deadline misses) meanwhile;
- **flood**: 21,700 one-track samples/s on 500 ids (the finding of issue 12 item 7), once
  the ingest phase's tracks are pruned: the loop's rate, the setpoints the autopilot got
  per second and the largest gap between two, every sample accounted for (``received =
  accepted + counted drops``), the RSS before and after. The daemon runs its default
  config, flight log included (in the run's temporary folder).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from apf_mav.bench.startup import child_env


class StatusLog:
    """The daemon's statuses as drained from a subscriber, with arrival times."""

    def __init__(self, sub: Any) -> None:
        self.sub = sub
        self.items: list[tuple[float, dict[str, Any]]] = []

    def poll(self) -> None:
        for _key, payload, _t in self.sub.drain():
            with contextlib.suppress(ValueError):
                self.items.append((time.perf_counter(), json.loads(bytes(payload))))

    def wait(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float) -> dict[str, Any]:
        deadline = time.perf_counter() + timeout_s
        while time.perf_counter() < deadline:
            self.poll()
            for _t, s in reversed(self.items):
                if pred(s):
                    return s
            time.sleep(0.02)
        raise RuntimeError(f"no daemon status as expected within {timeout_s} s")

    def between(self, t0: float, t1: float) -> list[dict[str, Any]]:
        return [s for t, s in self.items if t0 <= t <= t1]


def _flood(endpoint: str, rate: float, seconds: float, ids: int, batch: int,
           status: StatusLog) -> tuple[dict[str, Any], float, float]:
    """Run one flood process; its summary and the perf_counter window it published in."""
    proc = subprocess.Popen([sys.executable, "-m", "apf_mav.bench.flood", "--connect", endpoint,
                             "--rate", str(rate), "--seconds", str(seconds), "--ids", str(ids),
                             "--batch", str(batch)], stdout=subprocess.PIPE, env=child_env())
    t0 = time.perf_counter()
    try:
        while proc.poll() is None:
            status.poll()
            time.sleep(0.05)
        out = proc.stdout.read().decode() if proc.stdout is not None else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5.0)
    t1 = time.perf_counter() - 0.5  # the flood process lingers 0.5 s after its last put
    if proc.returncode != 0 or not out.strip():
        raise RuntimeError(f"the flood process failed ({proc.returncode})")
    return json.loads(out.strip().splitlines()[-1]), t0, t1


def _window(status: StatusLog, t0: float, t1: float) -> tuple[dict[str, Any], dict[str, Any],
                                                               list[dict[str, Any]]]:
    inside = status.between(t0 + 0.5, t1)
    if len(inside) < 2:
        raise RuntimeError("fewer than two daemon statuses during the phase")
    return inside[0], inside[-1], inside


def ingest_phase(endpoint: str, status: StatusLog, quick: bool) -> dict[str, Any]:
    """Tracks per second into the table with 1000 ids, and the loop's misses meanwhile."""
    sent, t0, t1 = _flood(endpoint, 60_000.0, 3.0 if quick else 6.0, 1000, 50, status)
    first, last, inside = _window(status, t0, t1)
    dt = last["stamp"] - first["stamp"]
    accepted = last["intake"]["accepted"] - first["intake"]["accepted"]
    return {"offered_tracks_per_s": sent["rate"], "ids": 1000, "tracks_per_sample": 50,
            "states": sorted({s["state"] for s in inside}),
            "accepted_tracks_per_s": accepted / dt if dt > 0 else None,
            "deadline_misses": last["loop"]["overruns"] - first["loop"]["overruns"],
            "loop_hz_min": min(s["loop"]["measured_rate_hz"] for s in inside),
            "seconds": dt}


def flood_phase(endpoint: str, status: StatusLog, setpoints: Callable[[], list[float]],
                rss: Callable[[], float | None], quick: bool) -> dict[str, Any]:
    """The 21.7k samples/s flood of issue 12 item 7, measured at the daemon and the
    autopilot."""
    # the ingest phase's thousand tracks pruned first (their timeout), so the flood meets
    # the daemon as it flies normally
    status.wait(lambda s: s["tracks"]["obstacles"] == 0, 30.0)
    before = rss()
    base = status.wait(lambda s: "intake" in s, 10.0)
    sent, t0, t1 = _flood(endpoint, 21_700.0, 4.0 if quick else 8.0, 500, 1, status)
    _, last, inside = _window(status, t0, t1)
    times = np.array([t0 + 0.5, *[t for t in setpoints() if t0 + 0.5 <= t <= t1], t1])
    gaps = np.diff(times)  # from the window's start to its end: no setpoint is one gap
    want = base["intake"]["received"] - base["intake"]["goal_received"] + sent["tracks"]
    end = status.wait(lambda s: s["intake"]["pending"] == 0 and s["intake"]["received"]
                      - s["intake"]["goal_received"] >= want, 30.0)

    def delta(block: str, key: str) -> int:
        return int(end[block][key]) - int(base[block][key])

    drops = sum(delta("intake", k) for k in ("superseded", "overflow", "coalesced", "own"))
    drops += sum(delta("rejected", k) for k in ("codec", "role", "goal", "table", "held"))
    received, accepted = delta("intake", "received"), delta("intake", "accepted")
    return {"offered_per_s": sent["rate"], "ids": 500, "sent": sent["tracks"],
            "loop_hz_min": min(s["loop"]["measured_rate_hz"] for s in inside),
            "deadline_misses": last["loop"]["overruns"] - inside[0]["loop"]["overruns"],
            "setpoints_per_s": float((len(times) - 2) / max(t1 - t0 - 0.5, 1e-9)),
            "max_gap_ms": float(1000.0 * gaps.max()),
            "states": sorted({s["state"] for s in inside}),
            "received": received, "accepted": accepted, "dropped_counted": drops,
            "accounted": accepted + drops == received,
            "rss_before_mb": before, "rss_after_mb": rss()}


def run_load(goal_put: Callable[[], object], status_sub: Any,
             setpoints: Callable[[], list[float]], rss: Callable[[], float | None],
             endpoint: str, quick: bool) -> dict[str, Any]:
    """Both phases, the goal kept fresh at 20 Hz meanwhile (``goal_put``); a phase that
    fails is reported as ``{"error": ...}``."""
    stop = threading.Event()

    def keep_goal() -> None:
        while not stop.wait(0.05):
            goal_put()

    keeper = threading.Thread(target=keep_goal, name="bench-goal", daemon=True)
    keeper.start()
    status = StatusLog(status_sub)
    load: dict[str, Any] = {}
    phases: tuple[tuple[str, Callable[[], dict[str, Any]]], ...] = (
        ("ingest", lambda: ingest_phase(endpoint, status, quick)),
        ("flood", lambda: flood_phase(endpoint, status, setpoints, rss, quick)))
    try:
        for name, phase in phases:
            try:
                load[name] = phase()
            except (OSError, RuntimeError, ValueError) as exc:
                load[name] = {"error": f"{type(exc).__name__}: {exc}"}
    finally:
        stop.set()
        keeper.join(2.0)
    return load
