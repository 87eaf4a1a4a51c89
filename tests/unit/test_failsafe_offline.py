"""The companion's failsafes and engage sequences, timed exactly: the daemon's own loop and
tick offline (:mod:`apf_mav.sim.chain`) against the mock autopilot's flight rules on a
manual clock. These are the checks the real-time e2e tier made with margins for a busy
machine; here the times are exact to the tick, and ``tests/e2e/test_failsafe.py`` keeps
the ones that need real processes (signals, the MAVSDK backend, the autopilot's own
offboard-loss failsafe, a killed goal publisher).

Timing contracts (docs/companion.md): a stale goal brakes within ``goal_stale_s`` + one
tick of its last measurement's stamp, stale telemetry within ``telemetry_stale_s`` + one
tick of the last position; the brake is zero setpoints for ``brake_s``, then the hold mode,
then nothing; a mode changed by someone else stops the setpoints that very tick and is
never taken back; a stop request brakes and hands over within ``shutdown_brake_s +
shutdown_hold_timeout_s``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from offline import companion_cfg, first, make_chain, scenario, setpoints, states, vehicle

from apf_mav.companion.engagement import State
from apf_mav.sim.chain import Chain, ChainResult

pytestmark = pytest.mark.unit

RATE_HZ = 20.0
PERIOD_S = 1.0 / RATE_HZ
GOAL_STALE_S, TELEMETRY_STALE_S, BRAKE_S = 0.6, 0.4, 0.5
FAILSAFE = {"failsafe": {"goal_stale_s": GOAL_STALE_S, "telemetry_stale_s": TELEMETRY_STALE_S,
                         "brake_s": BRAKE_S}}
EPS = 1e-9


def moving_goal_chain(**sections: dict[str, object]) -> Chain:
    """A PX4 multicopter following a goal moving north at 1 m/s (the e2e tier's flight)."""
    cfg = companion_cfg(**{**FAILSAFE, **sections})
    return make_chain(cfg, scenario(goal=(3.0, 0.0), goal_vel=(1.0, 0.0)), max_s=120.0)


def at_scenario_time(t_s: float, action: object) -> object:
    done = {"fired": False}

    def hook(chain: Chain) -> None:
        t = chain.world.scenario_time_s()
        if not done["fired"] and t is not None and t >= t_s:
            done["fired"] = True
            action(chain)  # type: ignore[operator]
    return hook


def stop_in_state(state: State, after_s: float = 0.0) -> object:
    seen: dict[str, float] = {}

    def hook(chain: Chain) -> None:
        if chain.companion.state == state:
            seen.setdefault("t", chain.clock.monotonic())
            if chain.clock.monotonic() - seen["t"] >= after_s:
                chain.stop()
    return hook


def assert_braked(result: ChainResult, brake_s: float, hold_s: float) -> None:
    """Zero setpoints from the brake tick until the hold is confirmed; none after."""
    during = [v for t, v, _ in setpoints(result) if brake_s - EPS <= t < hold_s]
    assert len(during) >= round(BRAKE_S * RATE_HZ)
    assert all(np.array_equal(v, np.zeros(3)) for v in during)
    assert [t for t, _, _ in setpoints(result) if t >= hold_s] == []


def goal_stamps(result: ChainResult) -> list[float]:
    return [json.loads(p)["stamp"] for r in result.records for k, p, _ in r.inputs.drained.tracks
            if k.endswith("/goal")]


def test_goal_publisher_gone_brakes_within_timeout_plus_one_tick() -> None:
    chain = moving_goal_chain()
    goal_key = chain.world.tracks[0][0]
    chain.every_tick(at_scenario_time(2.0, lambda c: c.world.drop_track(goal_key)))
    chain.every_tick(stop_in_state(State.HOLD, after_s=1.0))
    result = chain.run()
    last_stamp = max(goal_stamps(result))
    brake = next(r for r in result.records if r.outputs.decision.state == State.BRAKE)
    assert brake.outputs.decision.reason == "goal_stale"
    delay = brake.inputs.clock.wall_s - last_stamp
    assert GOAL_STALE_S < delay <= GOAL_STALE_S + PERIOD_S + EPS, delay
    hold_s = first(result, State.HOLD)
    brake_s = brake.inputs.clock.mono_s
    assert hold_s - brake_s >= BRAKE_S - EPS
    assert_braked(result, brake_s, hold_s)
    assert vehicle(chain).logic.mode == "LOITER"


def test_telemetry_stopped_brakes_within_timeout_plus_one_tick() -> None:
    chain = moving_goal_chain()
    link = vehicle(chain)
    marks: dict[str, float] = {}

    def cut(c: Chain) -> None:
        link.position_stream = False  # LOCAL_POSITION_NED switched off (interval -1)
        marks["last_position"] = link.telemetry().time_s  # type: ignore[union-attr]

    chain.every_tick(at_scenario_time(2.0, cut))
    chain.every_tick(stop_in_state(State.HOLD, after_s=0.5))
    result = chain.run()
    brake_s = first(result, State.BRAKE)
    delay = brake_s - marks["last_position"]
    assert TELEMETRY_STALE_S < delay <= TELEMETRY_STALE_S + PERIOD_S + EPS, delay
    assert next(r.outputs.decision.reason for r in result.records
                if r.outputs.decision.state == State.BRAKE) == "telemetry_stale"
    hold_s = first(result, State.HOLD)
    assert_braked(result, brake_s, hold_s)
    assert link.logic.mode == "LOITER"  # requested; the stale link cannot confirm it


def test_mode_changed_by_someone_else_is_never_taken_back() -> None:
    chain = moving_goal_chain()
    link = vehicle(chain)
    marks: dict[str, float] = {}

    def pilot(c: Chain) -> None:
        link.logic.set_mode("POSCTL", link.truth().time_s)
        marks["t"] = c.clock.monotonic()

    chain.every_tick(at_scenario_time(2.0, pilot))
    chain.every_tick(stop_in_state(State.PREEMPTED, after_s=5.0))
    result = chain.run()
    t_seen = marks["t"]  # the heartbeat shows it on this very tick
    pre = first(result, State.PREEMPTED)
    assert pre == t_seen
    assert next(r.outputs.decision.reason for r in result.records
                if r.outputs.decision.state == State.PREEMPTED) == "mode_changed:POSCTL"
    assert [t for t, _, _ in setpoints(result) if t >= t_seen] == []
    assert [c for c in link.commands if c[0] >= t_seen] == []
    assert link.logic.mode == "POSCTL"
    assert states(result)[-2:] == [State.PREEMPTED, State.STOPPED]


def test_stop_request_brakes_and_holds_within_the_bound() -> None:
    chain = moving_goal_chain()
    link = vehicle(chain)
    marks: dict[str, float] = {}

    def sigterm(c: Chain) -> None:
        marks["t"] = c.clock.monotonic()
        c.stop()

    chain.every_tick(at_scenario_time(2.0, sigterm))
    result = chain.run()
    f = chain.cfg.failsafe
    stopped = first(result, State.STOPPED)
    assert result.exit_code == 0
    assert stopped - marks["t"] <= f.shutdown_brake_s + f.shutdown_hold_timeout_s + PERIOD_S
    assert first(result, State.BRAKE) - marks["t"] <= PERIOD_S + EPS
    assert link.logic.mode == "LOITER"
    assert states(result)[-4:] == [State.ENGAGED, State.BRAKE, State.HANDOVER, State.STOPPED]


@pytest.mark.parametrize(("dialect", "vehicle_type", "takeoff", "sequence", "commands"), [
    ("px4", "multicopter", "offboard",
     [State.STREAMING, State.MODE_SWITCH, State.ARMING, State.TAKEOFF, State.ENGAGED],
     [("set_mode", "OFFBOARD"), ("arm", None)]),
    ("px4", "multicopter", "nav_takeoff",
     [State.ARMING, State.TAKEOFF, State.STREAMING, State.MODE_SWITCH, State.ENGAGED],
     [("arm", None), ("takeoff", 2.0), ("set_mode", "OFFBOARD")]),
    ("ardupilot", "multicopter", "offboard",
     [State.MODE_SWITCH, State.ARMING, State.TAKEOFF, State.ENGAGED],
     [("set_mode", "GUIDED"), ("arm", None), ("takeoff", 2.0)]),
    ("ardupilot", "rover", "offboard",
     [State.ARMING, State.STREAMING, State.MODE_SWITCH, State.ENGAGED],
     [("arm", None), ("set_mode", "GUIDED")]),
    ("px4", "rover", "offboard",
     [State.ARMING, State.STREAMING, State.MODE_SWITCH, State.ENGAGED],
     [("arm", None), ("set_mode", "OFFBOARD")]),
])
def test_engage_sequences_on_the_autopilots_own_rules(dialect: str, vehicle_type: str,
                                                      takeoff: str, sequence: list[State],
                                                      commands: list[tuple[str, object]]
                                                      ) -> None:
    cfg = companion_cfg(dialect, vehicle_type, engage={"px4_takeoff": takeoff})
    chain = make_chain(cfg, scenario(goal=(4.0, 0.0)), duration_s=1.0, max_s=120.0)
    result = chain.run()
    seen = states(result)
    assert seen[0] == State.READY  # the autopilot is there from the first tick
    assert [s for s in seen if s in sequence] == sequence
    link = vehicle(chain)
    engaged = first(result, State.ENGAGED)
    # the commands in order (a step not done within command_retry_s re-sends its own)
    sent = [(k, a) for t, k, a in link.commands if t <= engaged]
    assert [c for i, c in enumerate(sent) if i == 0 or sent[i - 1] != c] == commands
    at_engage = next(r.inputs.telemetry for r in result.records
                     if r.outputs.decision.state == State.ENGAGED)
    assert at_engage is not None and at_engage.armed
    assert at_engage.mode == ("OFFBOARD" if dialect == "px4" else "GUIDED")
    if vehicle_type == "multicopter":  # engaged at the take-off altitude (tolerance 0.5 m)
        assert -at_engage.pos_ned_m[2] == pytest.approx(2.0, abs=0.5)


def test_operator_engage_disengage_and_land() -> None:
    chain = make_chain(companion_cfg(engage={"mode": "operator"}), scenario(goal=(3.0, 0.0)),
                       start_on="immediate", max_s=120.0)
    link = vehicle(chain)
    script = {"ready": False}

    def operator(c: Chain) -> None:
        state, t = c.companion.state, c.clock.monotonic()
        if state == State.READY and not script["ready"]:
            script["ready"] = True
            script["ready_t"] = t
        elif state == State.READY and t - script["ready_t"] >= 2.0 and "engage" not in script:
            script["engage"] = t
            c.world.command(b'{"command": "engage"}')
        elif state == State.ENGAGED and "disengage" not in script and \
                np.hypot(*(link.truth().pos_ned_m[:2] - [3.0, 0.0])) < 0.5:
            script["disengage"] = t
            c.world.command(b"disengage")
        elif state == State.HOLD and "land" not in script:
            script["land"] = t
            c.world.command(b"land")
        elif state == State.LANDING and not link.logic.armed:
            c.stop()

    chain.every_tick(operator)
    result = chain.run()
    # operator mode: nothing happened in the 2 s before the engage
    assert all(r.outputs.decision.state == State.READY and not r.outputs.actions
               for r in result.records if script["ready_t"] <= r.inputs.clock.mono_s
               < script["engage"])
    assert states(result) == [State.READY, State.STREAMING, State.MODE_SWITCH,
                                  State.ARMING, State.TAKEOFF, State.ENGAGED, State.BRAKE,
                                  State.HANDOVER, State.HOLD, State.LANDING, State.STOPPED]
    brake = next(r for r in result.records if r.outputs.decision.state == State.BRAKE)
    assert brake.outputs.decision.reason == "operator"
    assert brake.inputs.clock.mono_s - script["disengage"] <= PERIOD_S + EPS
    assert ("set_mode", "LOITER") in [(k, a) for _, k, a in link.commands]
    assert ("set_mode", "LAND") in [(k, a) for _, k, a in link.commands]
    assert not link.logic.armed and link.truth().pos_ned_m[2] == pytest.approx(0.0, abs=0.05)
    bad = [s["rejected"] for s in result.statuses]
    assert all(b["command"] == 0 for b in bad)
    assert math.isfinite(result.sim_s)
