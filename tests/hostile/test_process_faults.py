"""Issue 12's process faults against the real daemon, one daemon each (each changes its
state): the 0.8 s SIGSTOP (item 10 and the stall brake) and a 3 s wall-clock step (the
"Also" paragraph: the world stamps from the clock at the sample, the companion re-bases).
Same rig and health checks as ``test_network_inputs.py``."""

from __future__ import annotations

import itertools
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from harness import GOAL_NED, RATE_HZ, rig

import sitl.world as world_module
from apf_mav.io.zenoh_io import ZenohSettings
from apf_mav.scenario import Scenario
from sitl.config import WorldConfig
from sitl.world import World

pytestmark = [pytest.mark.hostile, pytest.mark.e2e, pytest.mark.solo, pytest.mark.timeout(300)]

PERIOD_S = 1.0 / RATE_HZ


def _speed(m: Any) -> float:
    return math.sqrt(m.vx ** 2 + m.vy ** 2 + m.vz ** 2)


# 10 --------------------------------------------------------------------------------
def test_10_sigstop_brakes_once_and_sends_no_catch_up_burst(tmp_path: Path) -> None:
    with rig(tmp_path) as r:
        with r.window() as w:
            pass
        r.assert_healthy(w)
        os.kill(r.proc.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        threading.Event().wait(0.8)  # the fault itself: the process stopped 0.8 s
        os.kill(r.proc.pid, signal.SIGCONT)
        brake = r.wait_status(lambda s: s["state"] == "BRAKE", 10.0, "BRAKE")
        assert brake["failsafe_reason"] == "loop_stall" and brake["loop"]["stalls"] == 1
        hold = r.wait_status(lambda s: s["state"] == "HOLD", 10.0, "HOLD")
        assert hold["mode"] == "LOITER"
        # what the daemon sent after it resumed: past the 0.8 s hole in its own send stamps
        # (time_boot_ms, taken at the send; the tap may receive a setpoint sent just
        # before the stop after t_stop, and its receive times bunch whenever the test
        # process itself is descheduled)
        around = [(t, m) for t, m in r.tap.from_companion.items()
                  if t > t_stop - 0.5 and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
        holes = [i for i in range(1, len(around))
                 if around[i][1].time_boot_ms - around[i - 1][1].time_boot_ms >= 500]
        assert holes, "no 0.8 s hole in the daemon's send stamps: was it stopped?"
        after = around[holes[0]:]
        # the tick the stop interrupted may finish first (its field setpoint, stamped after
        # the hole); everything after it brakes
        if _speed(after[0][1]) != 0.0 and len(after) > 1:
            after = after[1:]
        times = [t for t, _ in after]
        sent_ms = [m.time_boot_ms for _, m in after]
        gaps = [(b - a) / 1000.0 for a, b in itertools.pairwise(sent_ms)]
        # a catch-up burst would send the missed 40 ticks' setpoints at once; the pacing
        # sends no setpoint of the same kind within half a period (by the tick's clock) of
        # the last, deadline or early tick, so no five periods hold more than ten (one
        # every half period) plus one. (A change of kind, brake then hold, goes out at
        # once: two zero setpoints 3 ms apart were seen in CI, which is not a burst.)
        most = max(sum(1 for b in sent_ms if a <= b < a + 5000 * PERIOD_S) for a in sent_ms)
        print(f"after the stop: first setpoint {times[0] - t_stop:.3f} s after it, "
              f"closest two {1000 * min(gaps):.1f} ms apart (sender's clock), at most "
              f"{most} in five periods, {len(times)} zero setpoints")
        assert most <= 11, (sent_ms[:12], gaps[:5])  # no burst
        assert all(_speed(m) == 0.0 for _, m in after)  # braking, then nothing
        # the operator takes it back: engaged again, at the full rate
        r.command_as_operator(b"engage")
        r.wait_status(lambda s: s["state"] == "ENGAGED", 30.0, "ENGAGED again")
        with r.window() as w2:
            pass
        r.assert_healthy(w2)
        assert r.status()["loop"]["stalls"] == 1


# the wall-clock step ---------------------------------------------------------------
class SteppedClock:
    """``sitl.world``'s ``time``: the real monotonic clock, a wall clock that steps."""

    def __init__(self) -> None:
        self.offset_s = 0.0

    def time(self) -> float:
        return time.time() + self.offset_s

    def monotonic(self) -> float:
        return time.monotonic()


STEP_S = 3.0


def test_a_wall_clock_step_neither_stales_nor_deletes_the_goal(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The world (in this process) and the daemon (``stepped_clock_run.py``) step their
    wall clocks by +3 s together, as one machine's clock does: the world's stamps follow
    (they are read at the sample), the daemon re-bases its table (counted as
    ``estimation.clock_steps``) and flies on, ENGAGED, at the full rate."""
    clock = SteppedClock()
    monkeypatch.setattr(world_module, "time", clock)
    scenario = Scenario.from_dict({
        "name": "hover", "ndim": 2, "duration_s": 600.0, "dt_s": 0.1,
        "robot": {"position": [0.0, 0.0], "radius_m": 0.5},
        "goal": {"motion": "constant_acceleration", "position": list(GOAL_NED[:2])}})

    def world(session: Any, ap: Any) -> SimpleNamespace:
        cfg = WorldConfig(zenoh=ZenohSettings(), vehicle="uav1", start_on="immediate",
                          track_rate_hz=20.0, position_std_m=0.05, velocity_std_m_s=0.05,
                          plane_z_ned_m=GOAL_NED[2], status_rate_hz=0.0,
                          out_dir=str(tmp_path / "world"))
        return SimpleNamespace(close=World(scenario, session, ap.truth, cfg).start().stop)

    wrapper = Path(__file__).with_name("stepped_clock_run.py")
    with rig(tmp_path, command=[sys.executable, str(wrapper), str(STEP_S)], goal=world) as r:
        with r.window() as w0:
            pass
        r.assert_healthy(w0)
        steps0 = r.counter("estimation", "clock_steps")
        with r.window(min_ticks=int(4 * RATE_HZ)) as w:  # longer than delete_after_s
            clock.offset_s += STEP_S
            os.kill(r.proc.pid, signal.SIGUSR1)
            r.wait_counter("estimation", "clock_steps", steps0 + 1)
        r.assert_healthy(w)
        assert all(s["tracks"]["goal"] == 1 and s["goal_age_s"] < 0.5 for s in w.statuses
                   if s["estimation"]["clock_steps"] > steps0)
        # the daemon's status is stamped by its stepped clock
        assert r.status()["stamp"] == pytest.approx(time.time() + STEP_S, abs=1.0)
        assert r.counter("estimation", "deleted") == 0
