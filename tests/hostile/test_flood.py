"""A flood of valid tracks does not starve the companion (issue 12 item 7; the hostile
suite's case 7, with a rig of its own: the flood comes from another process on a plain
endpoint of the daemon).

A real ``apf-mav run`` process (PX4 multicopter mock over real MAVLink/UDP, 50 Hz) is
ENGAGED on a goal published by this test at 20 Hz over real Zenoh; another process
(``python -m apf_mav.bench.flood``) then floods it with 20k+ valid obstacle tracks a
second on 500 ids. Measured, not assumed:

- the loop keeps its rate (>= 45 deadline ticks a second between the first and the last
  status of the flood) and the autopilot keeps getting setpoints (>= 45 a second, no gap
  over 100 ms, timed by a UDP tap in front of the mock);
- every sample is accounted for, exactly: what the two publishers sent is what the
  daemon's inboxes received, and that is what its filter accepted plus every drop counted
  by reason (superseded in the inbox, inbox overflow, coalesced in the tick, rejected);
- the daemon's resident memory after the flood is within 10 MB of before.

Every wait is on a condition (a status, a process's exit), never a fixed sleep.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import free_port, free_udp_port
from harness import MavlinkTap, as_deployed, rss_mb
from waiting import Feed

from apf_mav.demo.configs import to_toml
from apf_mav.io.encode import encode_track
from apf_mav.io.zenoh_io import (
    TrackPublisher,
    key_goal,
    key_status,
    loopback_settings,
    open_session,
)
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.hostile, pytest.mark.e2e, pytest.mark.solo, pytest.mark.timeout(240)]

RATE_HZ = 50.0
FLOOD_RATE = 21_700.0
FLOOD_S = 8.0
FLOOD_IDS = 500


class Goal:
    """The vehicle's goal at 20 Hz, hovering 3 m north; counts what it put."""

    def __init__(self, session: Any) -> None:
        self.pub = TrackPublisher(session, key_goal("apf", "uav1"), block=True)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.pub.put(encode_track(id="goal", role="goal", position=[3.0, 0.0, -2.0],
                                      velocity=[0.0, 0.0, 0.0], stamp=time.time(),
                                      position_std=0.05, velocity_std=0.05))
            self.sent += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def close(self) -> None:
        self.stop()
        self.pub.close()




@dataclass
class Rig:
    proc: subprocess.Popen[bytes]
    tap: MavlinkTap
    goal: Goal
    statuses: Feed[tuple[float, dict[str, Any]]]
    listen_port: int

    def wait_status(self, pred: Any, timeout_s: float, what: str) -> dict[str, Any]:
        return self.statuses.wait_for(lambda ts: pred(ts[1]), timeout_s, what)[1]

    def wait_ticks(self, ticks: int, timeout_s: float) -> dict[str, Any]:
        last = self.statuses.last()
        base = last[1]["loop"]["ticks"] if last else 0
        return self.wait_status(lambda s: s["loop"]["ticks"] >= base + ticks, timeout_s,
                                f"{ticks} more ticks")


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    zport, lport, cport = free_port(), free_port(), free_udp_port()
    cfg = {
        "vehicle": {"name": "uav1", "dialect": "px4", "type": "multicopter"},
        "mavlink": {"url": f"udpin://127.0.0.1:{cport}"},
        "zenoh": {"connect": [f"tcp/127.0.0.1:{zport}"],
                  "listen": [f"tcp/127.0.0.1:{lport}"]},
        "planner": {"vehicle": {"max_speed_m_s": 2.0, "max_accel_m_s2": 2.0}},
        "engage": {"mode": "auto", "takeoff_altitude_m": 2.0},
        "loop": {"rate_hz": RATE_HZ},
        "status": {"rate_hz": 5.0, "fleet_publish": False, "fleet_subscribe": False},
        # the flight log off: its writer's own cost under a flood (CPU, and its encoder's
        # buffers: 6-15 MB of RSS measured) is reported by apf-mav bench, which floods the
        # daemon with its default config; this test measures the drain itself
        "log": {"enabled": False},
    }
    path = tmp_path / "companion.toml"
    path.write_text(to_toml(cfg) + "\n")
    with open_session(loopback_settings(listen=str(zport))) as session:
        tap = MavlinkTap(cport)
        ap = MockAutopilot(AutopilotConfig(dialect="px4", vehicle="multicopter",
                                           links=[f"udpout://127.0.0.1:{tap.port}"])).start()
        statuses: Feed[tuple[float, dict[str, Any]]] = Feed()
        sub = session.declare_subscriber(key_status("apf", "uav1"), lambda sample: statuses.put(
            (time.monotonic(), json.loads(sample.payload.to_bytes()))))
        goal = Goal(session)
        log = open(tmp_path / "companion.log", "wb")
        proc = subprocess.Popen([sys.executable, "-m", "apf_mav", "run", "--config", str(path)],
                                stdout=log, stderr=subprocess.STDOUT)
        as_deployed(proc)
        r = Rig(proc, tap, goal, statuses, lport)
        try:
            r.wait_status(lambda s: s["state"] == "ENGAGED", 60.0, "ENGAGED")
            yield r
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
            sub.undeclare()
            goal.close()
            ap.stop()
            tap.close()
            log.close()


def test_flood_of_valid_tracks_keeps_the_rate_and_counts_every_drop(rig: Rig) -> None:
    rig.wait_ticks(int(2 * RATE_HZ), 30.0)  # settled, engaged, before the flood
    before_mb = rss_mb(rig.proc.pid)
    flood = subprocess.Popen(
        [sys.executable, "-m", "apf_mav.bench.flood", "--connect",
         f"tcp/127.0.0.1:{rig.listen_port}", "--rate", str(FLOOD_RATE), "--seconds",
         str(FLOOD_S), "--ids", str(FLOOD_IDS)], stdout=subprocess.PIPE)
    try:
        # the flood has begun once the daemon's inbox holds more than the goal's samples
        rig.wait_status(lambda s: s["intake"]["received"] > rig.goal.sent + 1000, 30.0,
                        "flood samples at the daemon")
        t0 = time.monotonic()
        out, _ = flood.communicate(timeout=FLOOD_S + 60.0)
    finally:
        if flood.poll() is None:
            flood.kill()
            flood.wait(5)
    t1 = time.monotonic() - 0.6  # the flood process lingers 0.5 s after its last put
    sent = json.loads(out.decode().strip().splitlines()[-1])
    print(f"flood: {sent['tracks']} tracks in {sent['seconds']:.2f} s ({sent['rate']:.0f}/s)")
    assert sent["rate"] >= 20_000, sent

    timed = [(t, s) for t, s in rig.statuses.items() if t0 + 0.5 <= t <= t1]
    assert len(timed) >= 2, "fewer than two statuses during the flood"
    during = [s for _, s in timed]
    rates = [s["loop"]["measured_rate_hz"] for s in during]

    def deadline_ticks(s: dict[str, Any]) -> int:  # early ticks are extra, not the rate
        return int(s["loop"]["ticks"] - s["loop"]["early"])

    (ta, sa), (tb, sb) = timed[0], timed[-1]
    loop_hz = (deadline_ticks(sb) - deadline_ticks(sa)) / (tb - ta)
    print(f"loop during the flood: {loop_hz:.1f} Hz over {tb - ta:.1f} s (statuses "
          f"{min(rates):.1f}-{max(rates):.1f} Hz), states "
          f"{sorted({s['state'] for s in during})}, overruns {during[-1]['loop']['overruns']}")
    # the loop's rate over the whole flood: its deadline ticks between the first and the
    # last status of the flood (one status's windowed figure dips on a busy machine)
    assert loop_hz >= 45.0, (loop_hz, rates)
    assert {s["state"] for s in during} == {"ENGAGED"}
    times = np.array(rig.tap.setpoint_times(t0, t1))
    gaps = np.diff(times)
    rate = len(gaps) / float(times[-1] - times[0])
    print(f"setpoints at the autopilot: {rate:.1f}/s, largest gap {1e3 * gaps.max():.1f} ms")
    assert rate >= 45.0
    assert gaps.max() <= 0.100

    # every sample accounted for: stop the goal, wait until every flood sample arrived
    # and nothing is pending (the goal's first samples went out before the daemon ran:
    # its inbox counts the goal samples it received)
    rig.goal.stop()
    s = rig.wait_status(lambda s: s["intake"]["received"] - s["intake"]["goal_received"]
                        == sent["tracks"] and s["intake"]["pending"] == 0, 30.0,
                        "all flood samples received")
    s = rig.wait_ticks(3, 10.0)
    i, rej = s["intake"], s["rejected"]
    total = i["received"]
    assert 0 < i["goal_received"] <= rig.goal.sent
    dropped = (i["superseded"] + i["overflow"] + i["coalesced"] + rej["codec"] + rej["role"]
               + rej["goal"] + rej["table"] + rej["held"] + i["own"])
    print(f"received {i['received']}: accepted {i['accepted']}, superseded "
          f"{i['superseded']}, overflow {i['overflow']}, coalesced {i['coalesced']}, "
          f"rejected {rej}")
    assert i["pending"] == 0 and i["taken"] == total - i["superseded"] - i["overflow"]
    assert i["accepted"] + dropped == total
    after_mb = rss_mb(rig.proc.pid)
    print(f"daemon RSS {before_mb:.1f} MB before, {after_mb:.1f} MB after the flood")
    assert after_mb - before_mb < 10.0
