"""The engagement state machine: a table of single transitions, then whole sequences."""

from __future__ import annotations

import dataclasses

import pytest

from apf_mav.companion.engagement import (
    Action,
    EngagementMachine,
    EngageParams,
    MachineState,
    Observation,
    Setpoint,
    State,
    may_fly_field,
    owns_vehicle,
    transition,
)
from apf_mav.companion.engagement import _setpoint as stream_of
from apf_mav.companion.sections import EngageSection, FailsafeSection

pytestmark = pytest.mark.unit

AUTO = EngageSection(mode="auto")
PX4_MC = EngageParams("px4", "multicopter", AUTO)
ARDU_MC = EngageParams("ardupilot", "multicopter", AUTO)
ARDU_ROVER = EngageParams("ardupilot", "rover", AUTO)
OPERATOR = EngageParams("px4", "multicopter")  # [engage] mode = "operator" (the default)
PX4_NAV = EngageParams("px4", "multicopter",  # NAV_TAKEOFF first
                       EngageSection(mode="auto", px4_takeoff="nav_takeoff"))

# A healthy PX4 multicopter hovering in OFFBOARD at 5 m with a fresh goal.
FLYING = Observation(now_s=100.0, telemetry_age_s=0.02, dialect="px4",
                     vehicle_type="multicopter", armed=True, mode="OFFBOARD", landed=False,
                     altitude_m=5.0, goal_age_s=0.05)
ON_GROUND = dataclasses.replace(FLYING, armed=False, mode="POSCTL", landed=True,
                                altitude_m=0.0)


def at(state: State, since_s: float = 99.0, **kw: object) -> MachineState:
    return dataclasses.replace(MachineState(), state=state, since_s=since_s,
                               **kw)  # type: ignore[arg-type]


def obs(base: Observation = FLYING, **kw: object) -> Observation:
    return dataclasses.replace(base, **kw)  # type: ignore[arg-type]


# (name, params, start state, observation, expected state, expected setpoint, actions)
TABLE = [
    ("no telemetry: keep waiting", PX4_MC, at(State.WAIT_AUTOPILOT),
     obs(ON_GROUND, telemetry_age_s=None), State.WAIT_AUTOPILOT, Setpoint.NONE, ()),
    ("stale telemetry: keep waiting", PX4_MC, at(State.WAIT_AUTOPILOT),
     obs(ON_GROUND, telemetry_age_s=0.8), State.WAIT_AUTOPILOT, Setpoint.NONE, ()),
    ("wrong dialect: keep waiting", PX4_MC, at(State.WAIT_AUTOPILOT),
     obs(ON_GROUND, dialect="ardupilot"), State.WAIT_AUTOPILOT, Setpoint.NONE, ()),
    ("wrong vehicle type: keep waiting", PX4_MC, at(State.WAIT_AUTOPILOT),
     obs(ON_GROUND, vehicle_type="rover"), State.WAIT_AUTOPILOT, Setpoint.NONE, ()),
    ("fresh telemetry: ready", PX4_MC, at(State.WAIT_AUTOPILOT), ON_GROUND,
     State.READY, Setpoint.NONE, ()),
    ("ready, auto, goal fresh: PX4 copter streams first", PX4_MC, at(State.READY),
     ON_GROUND, State.STREAMING, Setpoint.CLIMB, ()),
    ("ready, auto, goal fresh: arm (PX4 copter, NAV_TAKEOFF)", PX4_NAV, at(State.READY),
     ON_GROUND, State.ARMING, Setpoint.NONE, (Action("arm"),)),
    ("PX4 stream long enough on the ground: OFFBOARD", PX4_MC,
     at(State.STREAMING, since_s=98.0, streaming=True,
        steps=(State.MODE_SWITCH, State.ARMING, State.TAKEOFF)),
     ON_GROUND, State.MODE_SWITCH, Setpoint.CLIMB, (Action("set_mode", mode="OFFBOARD"),)),
    ("PX4 OFFBOARD seen on the ground: arm", PX4_MC,
     at(State.MODE_SWITCH, streaming=True, steps=(State.ARMING, State.TAKEOFF)),
     obs(ON_GROUND, mode="OFFBOARD"), State.ARMING, Setpoint.CLIMB, (Action("arm"),)),
    ("PX4 armed in OFFBOARD: climb on setpoints, no take-off command", PX4_MC,
     at(State.ARMING, streaming=True, owned=True, steps=(State.TAKEOFF,)),
     obs(ON_GROUND, mode="OFFBOARD", armed=True), State.TAKEOFF, Setpoint.CLIMB, ()),
    ("PX4 climbing, altitude reached: engaged", PX4_MC,
     at(State.TAKEOFF, streaming=True, owned=True), obs(altitude_m=4.6), State.ENGAGED,
     Setpoint.FIELD, ()),
    ("PX4 climbing, pilot takes over: preempted", PX4_MC,
     at(State.TAKEOFF, streaming=True, owned=True), obs(altitude_m=2.0, mode="POSCTL"),
     State.PREEMPTED, Setpoint.NONE, ()),
    ("PX4 arming refused until timeout, disarmed: ready", PX4_MC,
     at(State.ARMING, since_s=80.0, streaming=True, owned=True, last_command_s=99.9),
     obs(ON_GROUND, mode="OFFBOARD"), State.READY, Setpoint.NONE, ()),
    ("ready, auto, no goal: stay", PX4_MC, at(State.READY),
     obs(ON_GROUND, goal_age_s=None), State.READY, Setpoint.NONE, ()),
    ("ready, auto already used: stay", PX4_MC, at(State.READY, auto_pending=False),
     ON_GROUND, State.READY, Setpoint.NONE, ()),
    ("ready, operator mode, no command: stay", OPERATOR,
     at(State.READY, auto_pending=False), ON_GROUND, State.READY, Setpoint.NONE, ()),
    ("ready, operator engage: start streaming", OPERATOR, at(State.READY, auto_pending=False),
     obs(ON_GROUND, command="engage"), State.STREAMING, Setpoint.CLIMB, ()),
    ("ready, engage with stale goal: refused", OPERATOR, at(State.READY),
     obs(ON_GROUND, command="engage", goal_age_s=3.0), State.READY, Setpoint.NONE, ()),
    ("ready, telemetry lost: wait autopilot", PX4_MC, at(State.READY),
     obs(ON_GROUND, telemetry_age_s=2.0), State.WAIT_AUTOPILOT, Setpoint.NONE, ()),
    ("ArduPilot copter engages GUIDED first", ARDU_MC, at(State.READY),
     obs(ON_GROUND, dialect="ardupilot", mode="STABILIZE"), State.MODE_SWITCH,
     Setpoint.NONE, (Action("set_mode", mode="GUIDED"),)),
    ("ArduPilot rover arms first", ARDU_ROVER, at(State.READY),
     obs(ON_GROUND, dialect="ardupilot", vehicle_type="rover", mode="HOLD"),
     State.ARMING, Setpoint.NONE, (Action("arm"),)),
    ("armed: take off", PX4_NAV, at(State.ARMING, steps=(State.TAKEOFF, State.STREAMING,
                                                        State.MODE_SWITCH)),
     obs(ON_GROUND, armed=True), State.TAKEOFF, Setpoint.NONE,
     (Action("takeoff", altitude_m=5.0),)),
    ("arming, not yet armed, retry due", PX4_MC,
     at(State.ARMING, since_s=98.0, last_command_s=98.5), ON_GROUND, State.ARMING,
     Setpoint.NONE, (Action("arm"),)),
    ("arming, not yet armed, retry not due", PX4_MC,
     at(State.ARMING, since_s=99.5, last_command_s=99.5), ON_GROUND, State.ARMING,
     Setpoint.NONE, ()),
    ("arming timed out on the ground: ready with the reason", PX4_MC,
     at(State.ARMING, since_s=80.0, last_command_s=99.9), ON_GROUND, State.READY,
     Setpoint.NONE, ()),
    ("takeoff altitude reached: stream before the switch", PX4_NAV,
     at(State.TAKEOFF, steps=(State.STREAMING, State.MODE_SWITCH)),
     obs(mode="LOITER", altitude_m=4.7), State.STREAMING, Setpoint.CLIMB, ()),
    ("streamed long enough: ask for OFFBOARD", PX4_NAV,
     at(State.STREAMING, since_s=98.9, steps=(State.MODE_SWITCH,), streaming=True),
     obs(mode="LOITER"), State.MODE_SWITCH, Setpoint.CLIMB,
     (Action("set_mode", mode="OFFBOARD"),)),
    ("not streamed long enough: keep streaming", PX4_NAV,
     at(State.STREAMING, since_s=99.5, steps=(State.MODE_SWITCH,), streaming=True),
     obs(mode="LOITER"), State.STREAMING, Setpoint.CLIMB, ()),
    ("OFFBOARD seen: engaged, field setpoints", PX4_MC,
     at(State.MODE_SWITCH, streaming=True, last_command_s=99.0), FLYING, State.ENGAGED,
     Setpoint.FIELD, ()),
    ("engaged, all fresh: field", PX4_MC, at(State.ENGAGED), FLYING, State.ENGAGED,
     Setpoint.FIELD, ()),
    ("engaged, goal stale: brake", PX4_MC, at(State.ENGAGED), obs(goal_age_s=1.2),
     State.BRAKE, Setpoint.ZERO, ()),
    ("engaged, goal gone: brake", PX4_MC, at(State.ENGAGED), obs(goal_age_s=None),
     State.BRAKE, Setpoint.ZERO, ()),
    ("engaged, telemetry stale: brake", PX4_MC, at(State.ENGAGED),
     obs(telemetry_age_s=0.6), State.BRAKE, Setpoint.ZERO, ()),
    ("engaged, planner error: brake", PX4_MC, at(State.ENGAGED),
     obs(planner_error="non-finite"), State.BRAKE, Setpoint.ZERO, ()),
    ("engaged, pilot switched to POSCTL: preempted, no setpoint", PX4_MC,
     at(State.ENGAGED), obs(mode="POSCTL"), State.PREEMPTED, Setpoint.NONE, ()),
    ("engaged, disarmed by someone: preempted", PX4_MC, at(State.ENGAGED),
     obs(armed=False), State.PREEMPTED, Setpoint.NONE, ()),
    ("engaged, operator disengage: brake", PX4_MC, at(State.ENGAGED),
     obs(command="disengage"), State.BRAKE, Setpoint.ZERO, ()),
    ("engaged, operator land: land requested", PX4_MC, at(State.ENGAGED),
     obs(command="land"), State.HANDOVER, Setpoint.ZERO, (Action("set_mode", mode="LAND"),)),
    ("braking, brake time not over: zero", PX4_MC, at(State.BRAKE, since_s=99.5),
     FLYING, State.BRAKE, Setpoint.ZERO, ()),
    ("braking done: request hold mode", PX4_MC, at(State.BRAKE, since_s=98.9), FLYING,
     State.HANDOVER, Setpoint.ZERO, (Action("set_mode", mode="LOITER"),)),
    ("braking, pilot took it: preempted", PX4_MC, at(State.BRAKE, since_s=99.5),
     obs(mode="ALTCTL"), State.PREEMPTED, Setpoint.NONE, ()),
    ("handover, hold seen: hold, no setpoints", PX4_MC,
     at(State.HANDOVER, handover_mode="LOITER", last_command_s=99.0), obs(mode="LOITER"),
     State.HOLD, Setpoint.NONE, ()),
    ("handover, still offboard: retry the mode", PX4_MC,
     at(State.HANDOVER, handover_mode="LOITER", last_command_s=99.0), FLYING,
     State.HANDOVER, Setpoint.ZERO, (Action("set_mode", mode="LOITER"),)),
    ("handover timed out: hold anyway, no setpoints", PX4_MC,
     at(State.HANDOVER, since_s=96.0, handover_mode="LOITER", last_command_s=99.9),
     FLYING, State.HOLD, Setpoint.NONE, ()),
    ("ArduPilot copter hands over to BRAKE", ARDU_MC, at(State.BRAKE, since_s=98.0),
     obs(dialect="ardupilot", mode="GUIDED"), State.HANDOVER, Setpoint.ZERO,
     (Action("set_mode", mode="BRAKE"),)),
    ("hold, operator engage: re-engage skipping arm and takeoff", PX4_MC,
     at(State.HOLD, auto_pending=False), obs(mode="LOITER", command="engage"),
     State.STREAMING, Setpoint.CLIMB, ()),
    ("preempted, no command: never take the mode back", PX4_MC,
     at(State.PREEMPTED, auto_pending=False), obs(mode="POSCTL"), State.PREEMPTED,
     Setpoint.NONE, ()),
    ("preempted, auto mode does not re-engage", PX4_MC,
     at(State.PREEMPTED, auto_pending=True), obs(mode="POSCTL"), State.PREEMPTED,
     Setpoint.NONE, ()),
    ("shutdown while engaged: brake", PX4_MC, at(State.ENGAGED), obs(shutdown=True),
     State.BRAKE, Setpoint.ZERO, ()),
    ("shutdown braking over: hold requested", PX4_MC,
     at(State.BRAKE, since_s=99.6, shutting_down=True), obs(shutdown=True),
     State.HANDOVER, Setpoint.ZERO, (Action("set_mode", mode="LOITER"),)),
    ("shutdown, hold seen: stopped", PX4_MC,
     at(State.HANDOVER, shutting_down=True, handover_mode="LOITER", last_command_s=99.9),
     obs(mode="LOITER", shutdown=True), State.STOPPED, Setpoint.NONE, ()),
    ("shutdown when ready: stop at once", PX4_MC, at(State.READY), obs(ON_GROUND,
                                                                      shutdown=True),
     State.STOPPED, Setpoint.NONE, ()),
    ("shutdown when preempted: stop, leave the mode alone", PX4_MC, at(State.PREEMPTED),
     obs(mode="POSCTL", shutdown=True), State.STOPPED, Setpoint.NONE, ()),
]


@pytest.mark.parametrize(("name", "params", "start", "observation", "state", "setpoint",
                          "actions"), TABLE, ids=[row[0] for row in TABLE])
def test_transition(name: str, params: EngageParams, start: MachineState,
                    observation: Observation, state: State, setpoint: Setpoint,
                    actions: tuple[Action, ...]) -> None:
    new, decision = transition(start, observation, params)
    assert new.state == state
    assert decision.state == state
    assert decision.setpoint == setpoint
    assert decision.actions == actions


def test_failsafe_reasons_are_reported() -> None:
    cases = [(obs(goal_age_s=1.2), "goal_stale"), (obs(telemetry_age_s=0.6), "telemetry_stale"),
             (obs(mode="POSCTL"), "mode_changed:POSCTL"), (obs(armed=False), "disarmed"),
             (obs(planner_error="nan"), "planner_error:nan")]
    for observation, reason in cases:
        _, decision = transition(at(State.ENGAGED), observation, PX4_MC)
        assert decision.reason == reason


def test_goal_stale_threshold_is_the_configured_timeout() -> None:
    p = dataclasses.replace(PX4_MC, failsafe=FailsafeSection(goal_stale_s=0.4))
    assert transition(at(State.ENGAGED), obs(goal_age_s=0.4), p)[0].state == State.ENGAGED
    assert transition(at(State.ENGAGED), obs(goal_age_s=0.41), p)[0].state == State.BRAKE


def _run(machine: EngagementMachine, script: list[Observation]) -> list[State]:
    return [machine.step(o).state for o in script]


def test_px4_multicopter_nav_takeoff_sequence() -> None:
    m = EngagementMachine(PX4_NAV, now_s=0.0)
    t = 0.0
    seen = []
    ground = obs(ON_GROUND, now_s=t)
    for armed, mode, alt in [(False, "POSCTL", 0.0), (False, "POSCTL", 0.0),
                             (True, "POSCTL", 0.0), (True, "TAKEOFF", 2.0),
                             (True, "LOITER", 4.8), (True, "LOITER", 5.0),
                             (True, "LOITER", 5.0), (True, "OFFBOARD", 5.0)]:
        t += 0.6
        d = m.step(obs(ground, now_s=t, armed=armed, mode=mode, altitude_m=alt,
                       landed=alt < 0.5))
        seen.append((d.state, d.setpoint, d.actions))
    states = [s for s, _, _ in seen]
    assert states == [State.READY, State.ARMING, State.TAKEOFF, State.TAKEOFF,
                      State.STREAMING, State.STREAMING, State.MODE_SWITCH, State.ENGAGED]
    assert seen[1][2] == (Action("arm"),)
    assert seen[2][2] == (Action("takeoff", altitude_m=5.0),)
    assert seen[6][2] == (Action("set_mode", mode="OFFBOARD"),)
    # setpoints stream from STREAMING on, the field only once OFFBOARD is seen
    assert [sp for _, sp, _ in seen] == [Setpoint.NONE] * 4 + [Setpoint.CLIMB] * 3 + [
        Setpoint.FIELD]


def test_px4_multicopter_offboard_climb_sequence() -> None:
    m = EngagementMachine(PX4_MC, now_s=0.0)
    script = [(False, "POSCTL", 0.0), (False, "POSCTL", 0.0), (False, "POSCTL", 0.0),
              (False, "POSCTL", 0.0), (False, "OFFBOARD", 0.0), (True, "OFFBOARD", 0.0),
              (True, "OFFBOARD", 2.0), (True, "OFFBOARD", 4.6)]
    seen = []
    for k, (armed, mode, alt) in enumerate(script):
        d = m.step(obs(ON_GROUND, now_s=0.6 * (k + 1), armed=armed, mode=mode,
                       altitude_m=alt, landed=alt < 0.5))
        seen.append((d.state, d.setpoint, d.actions))
    assert [s for s, _, _ in seen] == [
        State.READY, State.STREAMING, State.STREAMING, State.MODE_SWITCH, State.ARMING,
        State.TAKEOFF, State.TAKEOFF, State.ENGAGED]
    assert seen[3][2] == (Action("set_mode", mode="OFFBOARD"),)
    assert seen[4][2] == (Action("arm"),)
    assert all(a == () for k, (_, _, a) in enumerate(seen) if k not in (3, 4))
    assert [sp for _, sp, _ in seen] == [Setpoint.NONE] + [Setpoint.CLIMB] * 6 + [
        Setpoint.FIELD]


def test_shutdown_finishes_within_the_bound_even_if_hold_never_shows() -> None:
    p = PX4_MC
    m = EngagementMachine(p)
    m.state = at(State.ENGAGED, since_s=0.0)
    t, done_at = 10.0, None
    while t < 15.0:
        d = m.step(obs(now_s=t, shutdown=True))  # the mode stays OFFBOARD throughout
        if d.done:
            done_at = t
            break
        t += 0.05
    assert done_at is not None
    bound = p.failsafe.shutdown_brake_s + p.failsafe.shutdown_hold_timeout_s
    assert done_at - 10.0 <= bound + 0.05 + 1e-9


def test_mode_taken_back_only_after_operator_engage() -> None:
    m = EngagementMachine(PX4_MC)
    m.state = at(State.ENGAGED, since_s=0.0, auto_pending=False)
    assert m.step(obs(now_s=1.0, mode="POSCTL")).setpoint == Setpoint.NONE
    for k in range(50):  # long after, goal and telemetry fresh: still hands off
        d = m.step(obs(now_s=2.0 + k, mode="POSCTL"))
        assert d.state == State.PREEMPTED and d.actions == () and d.setpoint == Setpoint.NONE
    d = m.step(obs(now_s=60.0, mode="POSCTL", command="engage"))
    assert d.state == State.STREAMING  # armed and airborne: straight to the stream


def test_owns_vehicle_is_the_machines_one_definition() -> None:
    # the companion owns the vehicle exactly in the states where it streams setpoints
    for state in State:
        for streaming in (False, True):
            ms = at(state, streaming=streaming)
            assert owns_vehicle(ms) == (stream_of(ms) != Setpoint.NONE), (state, streaming)
    assert owns_vehicle(at(State.TAKEOFF, streaming=True))
    assert not owns_vehicle(at(State.ARMING, streaming=False))
    # a shutdown in a streaming engage step brakes (it owned the vehicle), as the
    # emergency release on an escaped failure does
    new, d = transition(at(State.TAKEOFF, streaming=True, owned=True),
                        obs(altitude_m=1.0, shutdown=True), PX4_MC)
    assert new.state == State.BRAKE and d.setpoint == Setpoint.ZERO


def _observations() -> list[Observation]:
    out = []
    for base in (FLYING, ON_GROUND, obs(mode="LOITER"), obs(mode="GUIDED", dialect="ardupilot"),
                 obs(ON_GROUND, mode="GUIDED", dialect="ardupilot", armed=True),
                 obs(ON_GROUND, vehicle_type="rover", mode="HOLD", dialect="ardupilot")):
        for kw in ({}, {"command": "engage"}, {"planner_error": "planner"},
                   {"goal_age_s": 5.0}, {"telemetry_age_s": 2.0}, {"shutdown": True},
                   {"altitude_m": 0.0, "landed": True}):
            out.append(obs(base, **kw))
    return out


@pytest.mark.parametrize("params", [PX4_MC, PX4_NAV, ARDU_MC, ARDU_ROVER, OPERATOR],
                         ids=["px4", "px4_nav", "ardu_mc", "ardu_rover", "operator"])
def test_the_field_comes_only_when_the_tick_planned_ahead(params: EngageParams) -> None:
    """Whenever ``may_fly_field`` says no, the transition does not decide the field: the
    tick plans before the machine whenever the machine might need the plan."""
    seqs = [(), (State.MODE_SWITCH,), (State.TAKEOFF,), (State.STREAMING, State.MODE_SWITCH),
            (State.ARMING, State.TAKEOFF), params.engage_sequence()[1:]]
    for state in State:
        for steps in seqs:
            for flags in ({}, {"streaming": True}, {"owned": True, "streaming": True},
                          {"shutting_down": True}):
                ms = at(state, since_s=90.0, steps=steps, **flags)
                for o in _observations():
                    if may_fly_field(ms, o, params):
                        continue
                    _, d = transition(ms, o, params)
                    assert d.setpoint != Setpoint.FIELD, (state, steps, flags, o)


def test_planner_error_on_the_tick_that_would_engage_brakes_at_once() -> None:
    ms = at(State.TAKEOFF, streaming=True, owned=True)
    _, d = transition(ms, obs(altitude_m=4.6), PX4_MC)
    assert d.state == State.ENGAGED and d.setpoint == Setpoint.FIELD
    new, d = transition(ms, obs(altitude_m=4.6, planner_error="planner"), PX4_MC)
    assert new.state == State.BRAKE and d.setpoint == Setpoint.ZERO
    assert d.reason == "planner_error:planner"
