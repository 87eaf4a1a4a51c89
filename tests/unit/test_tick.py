"""The companion's tick, offline: the daemon's own loop against a simulated world and the
mock autopilot's flight rules on a manual clock (no sockets, deterministic).

One straight tick: the tracks are estimated once and the engagement machine is stepped
once per tick; acceleration feed-forward is decided in one place; the companion owns the
vehicle exactly when the machine says so, so a failure while it streams its own take-off
setpoints still brakes (the bug ``service._OWNING`` had: it left out the streaming engage
steps)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from flight_link import FlightLink, corrupted
from offline import companion_cfg, first, make_chain, scenario, setpoints, states, vehicle

from apf_mav.companion.engagement import Decision, EngagementMachine, Observation, State
from apf_mav.companion.setpoints import VehicleGeometry
from apf_mav.estimation import TrackEstimate, TrackSnapshot, TrackTable
from apf_mav.sim.chain import Chain

pytestmark = pytest.mark.unit


class BrokenInTakeoff(FlightLink):
    """Position samples turn NaN once the vehicle climbs on the companion's setpoints."""

    broken_at: float | None = None

    def telemetry(self) -> Any:
        tel = super().telemetry()
        if tel is not None and tel.armed and -tel.pos_ned_m[2] > 0.5:
            self.broken_at = self.broken_at or self._clock()
            return corrupted(tel)
        return tel


class DiesInTakeoff(FlightLink):
    """The link fails (raises) once the vehicle climbs on the companion's setpoints."""

    died_at: float | None = None

    def autopilot_alive(self) -> bool:
        tel = super().telemetry()
        if tel is not None and tel.armed and -tel.pos_ned_m[2] > 0.5:
            self.died_at = self._clock()
            raise RuntimeError("the link's receive thread died")
        return super().autopilot_alive()


def _stop_once_loiter_requested(chain: Chain) -> None:
    if any(k == "set_mode" and a == "LOITER" for _, k, a in vehicle(chain).commands):
        chain.stop()


TAKEOFF_20M = {"engage": {"takeoff_altitude_m": 20.0, "stream_before_mode_s": 0.3}}


def test_broken_position_in_streaming_takeoff_brakes() -> None:
    chain = make_chain(companion_cfg(**TAKEOFF_20M), scenario(), link_class=BrokenInTakeoff,
                       max_s=60.0)
    chain.every_tick(_stop_once_loiter_requested)
    result = chain.run()
    link = chain.link
    assert isinstance(link, BrokenInTakeoff) and link.broken_at is not None
    assert State.TAKEOFF in states(result)
    after = [(t, v) for t, v, _ in setpoints(result) if t >= link.broken_at]
    assert after, "no setpoint after the failure"
    # from the tick that saw the broken position on: zero velocity (a brake), never NaN
    assert all(np.array_equal(v, np.zeros(3)) for _, v in after)
    brake = first(result, State.BRAKE)
    assert brake - link.broken_at <= chain.scheduler.period_s + 1e-9
    reasons = {r.outputs.decision.reason for r in result.records}
    assert "telemetry_stale" in reasons
    assert result.statuses[-1]["rejected"]["telemetry"] > 0
    assert any(k == "set_mode" and a == "LOITER" for _, k, a in vehicle(chain).commands)
    assert result.exit_code == 0


def test_a_failure_escaping_a_streaming_takeoff_still_brakes() -> None:
    chain = make_chain(companion_cfg(**TAKEOFF_20M), scenario(), link_class=DiesInTakeoff,
                       max_s=60.0)
    with pytest.raises(RuntimeError, match="receive thread died"):
        chain.run()
    link = vehicle(chain)
    assert isinstance(link, DiesInTakeoff) and link.died_at is not None
    assert chain.companion.state == State.TAKEOFF  # streaming: the companion owned it
    t, vel, acc = link.sent[-1]
    assert t == link.died_at and np.array_equal(vel, np.zeros(3)) and acc is None
    assert link.commands[-1][1:] == ("set_mode", "LOITER")


class CountingMachine(EngagementMachine):
    steps = 0

    def step(self, obs: Observation) -> Decision:
        self.steps += 1
        return super().step(obs)


class CountingTable(TrackTable):
    reads = prunes = 0

    def snapshot(self, t_s: float) -> TrackSnapshot:
        self.reads += 1
        return super().snapshot(t_s)

    def estimates(self, t_s: float) -> list[TrackEstimate]:
        raise AssertionError("the tick reads the table through one snapshot")

    def prune(self, t_s: float) -> int:
        self.prunes += 1
        return super().prune(t_s)


def test_one_estimate_and_one_machine_step_per_tick() -> None:
    sc = scenario(goal=(6.0, 2.0), obstacles=[{"id": "ball", "motion": "constant_acceleration",
                                               "position": [3.0, 1.5], "velocity": [0.0, 0.0],
                                               "acceleration": [0.0, 0.0],
                                               "shape": {"type": "sphere", "radius": 0.3}}])
    chain = make_chain(companion_cfg(), sc, duration_s=3.0)
    tick = chain.companion.tick
    machine = CountingMachine(tick.machine.params)
    table = CountingTable(tick.cfg.estimation)
    tick.machine, tick.intake.table = machine, table
    result = chain.run()
    assert {State.ENGAGED, State.BRAKE, State.STOPPED} <= set(states(result))
    assert machine.steps == len(result.records) == table.reads == table.prunes


@pytest.mark.parametrize(("dialect", "vehicle_type", "feedforward", "expect_acc"), [
    ("px4", "multicopter", True, True),
    ("px4", "multicopter", False, False),
    ("ardupilot", "rover", True, False),  # never to an ArduPilot rover, whatever the config
])
def test_acceleration_feedforward_is_decided_once(dialect: str, vehicle_type: str,
                                                  feedforward: bool, expect_acc: bool) -> None:
    cfg = companion_cfg(dialect, vehicle_type, loop={"accel_feedforward": feedforward})
    assert VehicleGeometry.from_config(cfg).accel_feedforward == expect_acc
    result = make_chain(cfg, scenario(goal=(6.0, 3.0)), duration_s=2.0).run()
    field = [r.outputs.setpoint for r in result.records
             if r.outputs.decision.state == State.ENGAGED and r.outputs.setpoint is not None]
    assert field
    assert all((s.acc_ned_m_s2 is not None) == expect_acc for s in field)



def test_reporter_status_and_fleet_follow_the_tick() -> None:
    sc = scenario(goal=(6.0, 2.0), obstacles=[{"id": "ball", "motion": "constant_acceleration",
                                               "position": [3.0, -3.0], "velocity": [0.0, 0.0],
                                               "acceleration": [0.0, 0.0],
                                               "shape": {"type": "sphere", "radius": 0.3}}])
    chain = make_chain(companion_cfg(status={"rate_hz": 10.0, "fleet_rate_hz": 5.0}), sc,
                       duration_s=3.0)
    result = chain.run()
    by_wall = {r.inputs.clock.wall_s: r for r in result.records}
    assert len(result.statuses) == pytest.approx(len(result.records) / 2, abs=1)  # 10 of 20 Hz
    for st in result.statuses:
        rec = by_wall[st["stamp"]]  # the status of that very tick
        assert st["state"] == rec.outputs.decision.state.value
        assert st["loop"]["ticks"] == rec.inputs.info.index + 1
        entered = next(r for r in result.records if r.outputs.decision.state.value
                       == st["state"] and r.inputs.clock.wall_s <= st["stamp"]
                       and all(x.outputs.decision.state.value == st["state"]
                               for x in result.records
                               if r.inputs.clock.wall_s <= x.inputs.clock.wall_s
                               <= st["stamp"]))
        assert st["state_since"] == pytest.approx(entered.inputs.clock.wall_s, abs=1e-6)
    engaged = [st for st in result.statuses if st["state"] == "ENGAGED"]
    assert engaged and all(st["tracks"] == {"goal": 1, "obstacles": 1, "fleet": 0}
                           for st in engaged)
    assert all(st["planner_mode"] == "field" and st["min_clearance_m"] > 0 for st in engaged)
    last = result.statuses[-1]
    upto = [r for r in result.records if r.inputs.clock.wall_s <= last["stamp"]]
    assert last["setpoints_sent"] == sum(r.outputs.setpoint is not None for r in upto)
    assert last["link"]["setpoints_sent"] == last["setpoints_sent"]  # the link's own count
    fleet = [json.loads(p) for p in result.fleet]
    assert len(fleet) >= 3 * 5 - 1
    assert all(f["id"] == "uav1" and f["role"] == "obstacle"
               and f["shape"] == {"type": "sphere", "radius": 0.7} for f in fleet)
