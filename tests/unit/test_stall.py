"""A stalled loop (issue 12, the SIGSTOP finding): after the process is stopped 0.8 s and
resumes, the tick that starts later than ``failsafe.telemetry_stale_s`` after the previous
one brakes (``loop_stall``, counted), and the catch-up tick run at once after it sends no
second setpoint: never a burst. Offline, through the daemon's own loop, on a scheduler
that stalls exactly like ``DeadlineScheduler`` does after a SIGSTOP: the late tick, then
one at once, then back on the grid."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from offline import companion_cfg, first, make_chain, scenario, states

import apf_mav.sim.chain as chain_module
from apf_mav.companion.clock import ManualClock
from apf_mav.companion.engagement import State
from apf_mav.companion.loop import SteppedScheduler, TickInfo

pytestmark = pytest.mark.unit

RATE_HZ = 20.0
PERIOD_S = 1.0 / RATE_HZ
STOP_S = 0.8
CATCH_UP_S = 0.0024


class StallingScheduler(SteppedScheduler):
    """A stepped scheduler that, once the companion is ENGAGED for ``after`` ticks, stops
    the process for ``STOP_S`` (the clock and the vehicle move on), then ticks late, then
    at once (``CATCH_UP_S`` later), then on a new grid."""

    armed_at: int | None = None
    stalled_at: float | None = None

    def __init__(self, rate_hz: float, clock: ManualClock, on_advance: Any = None) -> None:
        super().__init__(rate_hz, clock, on_advance)
        self._queue: list[float] = []
        self.engaged_ticks = 0

    def wait(self) -> TickInfo:
        if self._queue:
            dt = self._queue.pop(0)
            self._clock.advance(dt)
            if self._on_advance is not None:
                self._on_advance(dt)
            now = self._clock.monotonic()
            if not self._queue:  # back on a grid from here
                self._start = now - self.index * self.period_s
            info = TickInfo(self.index, now, now, 0)
            self.index += 1
            return info
        return super().wait()

    def stall(self) -> None:
        self.stalled_at = self._clock.monotonic()
        self._queue = [PERIOD_S + STOP_S, CATCH_UP_S]


def test_a_stall_brakes_once_and_sends_no_catch_up_burst(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(chain_module, "SteppedScheduler", StallingScheduler)
    chain = make_chain(companion_cfg(failsafe={"telemetry_stale_s": 0.5}),
                       scenario(goal=(30.0, 0.0)), start_on="immediate", max_s=60.0)
    sched = chain.scheduler
    assert isinstance(sched, StallingScheduler)

    def hook(c: Any) -> None:
        if c.companion.state == State.ENGAGED:
            sched.engaged_ticks += 1
            if sched.engaged_ticks == 40 and sched.stalled_at is None:
                sched.stall()
        if c.companion.state == State.HOLD:
            c.stop()

    chain.every_tick(hook)
    result = chain.run()
    assert sched.stalled_at is not None
    late = next(r for r in result.records if r.inputs.clock.mono_s > sched.stalled_at)
    assert late.inputs.clock.mono_s - sched.stalled_at == pytest.approx(PERIOD_S + STOP_S)
    # the late tick brakes at once, with a zero setpoint
    assert late.outputs.decision.state == State.BRAKE
    assert late.outputs.decision.reason == "loop_stall"
    assert late.outputs.setpoint is not None
    assert np.all(late.outputs.setpoint.vel_ned_m_s == 0.0)
    # the catch-up tick 2.4 ms later sends nothing: no two setpoints closer than half a
    # period in the whole run
    catch_up = result.records[result.records.index(late) + 1]
    assert catch_up.inputs.clock.mono_s - late.inputs.clock.mono_s == pytest.approx(CATCH_UP_S)
    assert catch_up.outputs.decision.state == State.BRAKE and catch_up.outputs.setpoint is None
    sent = [r.inputs.clock.mono_s for r in result.records if r.outputs.setpoint is not None]
    assert min(np.diff(sent)) >= 0.5 * PERIOD_S
    assert states(result)[-5:] == [State.ENGAGED, State.BRAKE, State.HANDOVER, State.HOLD,
                                    State.STOPPED]
    assert first(result, State.HOLD) > late.inputs.clock.mono_s
    braking = [s for s in result.statuses if s["state"] == "BRAKE"][-1]
    assert braking["failsafe_reason"] == "loop_stall"
    assert braking["loop"]["stalls"] == 1 and braking["loop"]["catchup_skipped"] == 1
    assert result.statuses[-1]["loop"]["stalls"] == 1


def test_ticks_on_the_grid_never_stall_nor_skip_a_setpoint() -> None:
    chain = make_chain(companion_cfg(), scenario(goal=(5.0, 0.0)), start_on="immediate",
                       duration_s=5.0, max_s=60.0)
    result = chain.run()
    assert result.statuses[-1]["loop"]["stalls"] == 0
    assert result.statuses[-1]["loop"]["catchup_skipped"] == 0
    owned = [r for r in result.records if r.outputs.decision.setpoint.value != "none"]
    assert owned and all(r.outputs.setpoint is not None for r in owned)


def test_the_machine_brakes_on_a_stall_only_where_it_flies() -> None:
    import dataclasses

    from apf_mav.companion.engagement import transition
    from apf_mav.companion.engagement_types import (
        EngageParams,
        MachineState,
        Observation,
        Setpoint,
    )

    p = EngageParams("px4", "multicopter")
    flying = Observation(now_s=100.0, telemetry_age_s=0.02, dialect="px4",
                         vehicle_type="multicopter", armed=True, mode="OFFBOARD",
                         landed=False, altitude_m=5.0, goal_age_s=0.05, stalled=True)
    engaged = MachineState(state=State.ENGAGED, since_s=90.0, owned=True)
    _, d = transition(engaged, flying, p)
    assert (d.state, d.setpoint, d.reason) == (State.BRAKE, Setpoint.ZERO, "loop_stall")
    takeoff = MachineState(state=State.TAKEOFF, since_s=99.0, owned=True, streaming=True)
    _, d = transition(takeoff, dataclasses.replace(flying, altitude_m=1.0), p)
    assert (d.state, d.reason) == (State.BRAKE, "loop_stall")
    # someone else took the vehicle during the stall: hands off, no brake setpoint
    _, d = transition(engaged, dataclasses.replace(flying, mode="POSCTL"), p)
    assert (d.state, d.setpoint) == (State.PREEMPTED, Setpoint.NONE)
    # idle: nothing to brake
    hold = MachineState(state=State.HOLD, since_s=90.0, auto_pending=False)
    _, d = transition(hold, dataclasses.replace(flying, mode="LOITER"), p)
    assert (d.state, d.setpoint) == (State.HOLD, Setpoint.NONE)
