"""The engagement state machine: when the companion may fly the vehicle, and how it lets go.

Pure: :func:`transition` maps (state, observation) to (state, decision) and does no I/O.
The tick (:mod:`apf_mav.companion.tick`) builds one :class:`Observation` per tick from
telemetry, the track table and the planner (planned ahead when :func:`may_fly_field`),
steps the machine exactly once, then carries out the :class:`Decision`: the MAVLink
commands to send (non-blocking) and which setpoint to stream. :func:`owns_vehicle` says
whether the companion is the one sending setpoints.

States (the ``state`` field of the status message)::

    WAIT_AUTOPILOT  no fresh telemetry from the pinned autopilot (or the wrong dialect/type)
    READY           autopilot seen; waiting for an engage (config ``auto`` or an operator)
    MODE_SWITCH     asking for OFFBOARD (PX4) / GUIDED (ArduPilot), waiting to see it
    ARMING          arm command sent, waiting for the armed flag
    TAKEOFF         take-off command sent, waiting for the take-off altitude (multicopter)
    STREAMING       zero setpoints streamed before asking for OFFBOARD (PX4 needs > 2 Hz
                    for about 1 s before it accepts the switch)
    ENGAGED         the planner's setpoints stream every tick
    BRAKE           zero velocity setpoints for ``brake_s`` (a failsafe or a disengage)
    HANDOVER        hold (or land) mode requested; zero setpoints until it is confirmed
    HOLD            the vehicle holds in the autopilot's hold mode; no setpoints
    LANDING         land mode confirmed; no setpoints
    PREEMPTED       someone else (pilot, ground station, autopilot failsafe) changed the
                    mode or disarmed: no setpoints, the mode is never taken back until an
                    operator sends ``engage`` again
    STOPPED         shutdown finished; the process exits

Engage sequences (skipping steps already satisfied, e.g. armed and airborne)::

    PX4 multicopter        STREAMING -> MODE_SWITCH (OFFBOARD) -> ARMING -> TAKEOFF
                           (a climb on our own velocity setpoints) -> ENGAGED; or, with
                           ``px4_offboard_takeoff=False``, ARMING -> TAKEOFF (NAV_TAKEOFF)
                           -> STREAMING -> MODE_SWITCH -> ENGAGED
    ArduPilot multicopter  MODE_SWITCH (GUIDED) -> ARMING -> TAKEOFF (NAV_TAKEOFF) -> ENGAGED
    rover (both)           ARMING -> STREAMING -> MODE_SWITCH -> ENGAGED

Once the engage sequence has seen OFFBOARD/GUIDED, a different mode is someone else's
doing (PREEMPTED), exactly as when ENGAGED.

Safety contracts: the setpoint is ``NONE`` in every state where the companion does not own
the vehicle, so a stale setpoint is never sent; an external mode change is acted on in the
tick it is observed; a shutdown brakes and hands over a hold mode within
``shutdown_brake_s + shutdown_hold_timeout_s``.
"""

from __future__ import annotations

import dataclasses
import math

from apf_mav.companion.engagement_types import (
    COMMANDS,
    ENGAGE_STEPS,
    IDLE_STATES,
    Action,
    Command,
    Decision,
    EngageParams,
    MachineState,
    Observation,
    Setpoint,
    State,
    owns_vehicle,
)

__all__ = ["COMMANDS", "ENGAGE_STEPS", "Action", "Command", "Decision", "EngageParams",
           "EngagementMachine", "MachineState", "Observation", "Setpoint", "State",
           "may_fly_field", "owns_vehicle", "transition"]


def _enter(ms: MachineState, state: State, now_s: float,
           **changes: object) -> MachineState:
    return dataclasses.replace(ms, state=state, since_s=now_s, last_command_s=None,
                               **changes)  # type: ignore[arg-type]


def _fresh(age_s: float | None, limit_s: float) -> bool:
    return age_s is not None and math.isfinite(age_s) and age_s <= limit_s


def _telemetry_ok(obs: Observation, p: EngageParams) -> bool:
    return _fresh(obs.telemetry_age_s, p.failsafe.telemetry_stale_s)


def _airborne(obs: Observation, p: EngageParams) -> bool:
    if p.vehicle_type == "rover":
        return obs.armed
    if obs.landed is not None:
        return obs.armed and not obs.landed
    return obs.armed and (obs.altitude_m or 0.0) > p.engage.takeoff_tolerance_m


def _step_done(step: State, obs: Observation, p: EngageParams, ms: MachineState) -> bool:
    if step == State.MODE_SWITCH:
        return obs.mode == p.offboard_mode
    if step == State.ARMING:
        return obs.armed
    if step == State.TAKEOFF:
        return (obs.altitude_m is not None
                and obs.altitude_m >= p.engage.takeoff_altitude_m - p.engage.takeoff_tolerance_m)
    return obs.now_s - ms.since_s >= p.engage.stream_before_mode_s  # STREAMING


def _step_action(step: State, p: EngageParams) -> Action | None:
    if step == State.MODE_SWITCH:
        return Action("set_mode", mode=p.offboard_mode)
    if step == State.ARMING:
        return Action("arm")
    if step == State.TAKEOFF and not (p.dialect == "px4" and p.px4_offboard_takeoff):
        return Action("takeoff", altitude_m=p.engage.takeoff_altitude_m)
    return None


def _setpoint(ms: MachineState) -> Setpoint:
    if ms.state == State.ENGAGED:
        return Setpoint.FIELD
    if ms.state in (State.BRAKE, State.HANDOVER):
        return Setpoint.ZERO
    if ms.state in ENGAGE_STEPS and ms.streaming:
        return Setpoint.CLIMB
    return Setpoint.NONE


def may_fly_field(ms: MachineState, obs: Observation, p: EngageParams) -> bool:
    """False when the transition from ``ms`` on ``obs`` cannot decide
    :attr:`Setpoint.FIELD`: the tick then need not plan before stepping the machine (when
    True it plans and hands the planner's error, if any, to the machine).

    ENGAGED always may; an engage step only once it is done and no STREAMING step lies
    ahead (entering STREAMING ends a transition: the stream must run first); an idle state
    only on an engage (operator or auto) with no STREAMING step in the sequence; nothing
    while shutting down.
    """
    if ms.shutting_down or obs.shutdown:
        return False
    if ms.state == State.ENGAGED:
        return True
    if ms.state in ENGAGE_STEPS:
        return State.STREAMING not in ms.steps and _step_done(ms.state, obs, p, ms)
    if ms.state in IDLE_STATES:
        wants = obs.command == "engage" or (
            ms.state == State.READY and p.auto_engage and ms.auto_pending)
        return wants and State.STREAMING not in p.engage_sequence()
    return False


def _can_engage(obs: Observation, p: EngageParams) -> str | None:
    """None when an engage may start, else the reason it may not."""
    if not _telemetry_ok(obs, p):
        return "telemetry_stale"
    if not _fresh(obs.goal_age_s, p.failsafe.goal_stale_s):
        return "no_goal"
    return None


def _start_engage(ms: MachineState, obs: Observation,
                  p: EngageParams) -> tuple[MachineState, list[Action]]:
    ms = dataclasses.replace(ms, steps=p.engage_sequence(), streaming=False, reason=None,
                             auto_pending=False, handover_mode=None, owned=False)
    return _advance(ms, obs, p)


def _advance(ms: MachineState, obs: Observation,
             p: EngageParams) -> tuple[MachineState, list[Action]]:
    """Move through the remaining engage steps that are already satisfied (the current
    state, if an engage step, has just been completed)."""
    if ms.state == State.MODE_SWITCH:
        ms = dataclasses.replace(ms, owned=True)
    while ms.steps:
        step, rest = ms.steps[0], ms.steps[1:]
        ms = _enter(ms, step, obs.now_s, steps=rest,
                    streaming=ms.streaming or step == State.STREAMING)
        if step == State.MODE_SWITCH and _step_done(step, obs, p, ms):
            ms = dataclasses.replace(ms, owned=True)
            continue
        if step == State.STREAMING or not _step_done(step, obs, p, ms):
            action = _step_action(step, p)
            if action is None:
                return ms, []
            return dataclasses.replace(ms, last_command_s=obs.now_s), [action]
    if obs.planner_error is not None:  # the very first field setpoint is unusable
        return _begin_brake(ms, obs, p, f"planner_error:{obs.planner_error}")
    return _enter(ms, State.ENGAGED, obs.now_s), []


def _begin_brake(ms: MachineState, obs: Observation, p: EngageParams,
                 reason: str) -> tuple[MachineState, list[Action]]:
    if ms.state in ENGAGE_STEPS and not obs.armed:
        return _enter(ms, State.READY, obs.now_s, steps=(), reason=reason), []
    return _enter(ms, State.BRAKE, obs.now_s, steps=(), reason=reason), []


def _begin_handover(ms: MachineState, obs: Observation,
                    p: EngageParams) -> tuple[MachineState, list[Action]]:
    mode = p.land_mode if p.failsafe.after_brake == "land" and not ms.shutting_down else p.hold_mode
    ms = _enter(ms, State.HANDOVER, obs.now_s, handover_mode=mode)
    return dataclasses.replace(ms, last_command_s=obs.now_s), [Action("set_mode", mode=mode)]


def _begin_shutdown(ms: MachineState, obs: Observation,
                    p: EngageParams) -> tuple[MachineState, list[Action]]:
    ms = dataclasses.replace(ms, shutting_down=True)
    if owns_vehicle(ms) and ms.state != State.HANDOVER:
        return _enter(ms, State.BRAKE, obs.now_s, steps=(), reason="shutdown"), []
    if ms.state == State.HANDOVER:
        return ms, []
    if ms.state in ENGAGE_STEPS and obs.armed and obs.mode != p.hold_mode:
        return _begin_handover(dataclasses.replace(ms, reason="shutdown"), obs, p)
    return _enter(ms, State.STOPPED, obs.now_s, reason=ms.reason or "shutdown"), []


def _external_change(ms: MachineState, obs: Observation, p: EngageParams) -> str | None:
    """The reason when someone else took the vehicle, else None."""
    if not obs.armed:
        return "disarmed"
    allowed = {p.offboard_mode}
    if ms.state == State.HANDOVER and ms.handover_mode:
        allowed.add(ms.handover_mode)
    if obs.mode is not None and obs.mode not in allowed:
        return f"mode_changed:{obs.mode}"
    return None


# --- per-state handlers: (ms, obs, p) -> (ms, actions) ---------------------------------

def _on_wait(ms: MachineState, obs: Observation,
             p: EngageParams) -> tuple[MachineState, list[Action]]:
    if not _telemetry_ok(obs, p):
        return ms, []
    if obs.dialect is not None and obs.dialect != p.dialect:
        return dataclasses.replace(
            ms, reason=f"dialect_mismatch: expected {p.dialect}, autopilot is {obs.dialect}"), []
    if obs.vehicle_type is not None and obs.vehicle_type != p.vehicle_type:
        return dataclasses.replace(
            ms, reason=f"vehicle_mismatch: expected {p.vehicle_type}, autopilot is "
                       f"{obs.vehicle_type}"), []
    return _enter(ms, State.READY, obs.now_s, reason=None), []


def _on_idle(ms: MachineState, obs: Observation,
             p: EngageParams) -> tuple[MachineState, list[Action]]:
    """READY, HOLD, LANDING, PREEMPTED: nothing streams; wait for an engage."""
    if ms.state == State.READY and not _telemetry_ok(obs, p):
        return _enter(ms, State.WAIT_AUTOPILOT, obs.now_s, reason="telemetry_stale"), []
    wants = obs.command == "engage" or (
        ms.state == State.READY and p.auto_engage and ms.auto_pending)
    if obs.command == "land" and obs.armed and ms.state != State.LANDING:
        ms = _enter(ms, State.LANDING, obs.now_s, reason="operator")
        return ms, [Action("set_mode", mode=p.land_mode)]
    if not wants:
        return ms, []
    refusal = _can_engage(obs, p)
    if refusal is not None:
        if obs.command == "engage":
            return dataclasses.replace(ms, reason=f"engage_refused:{refusal}"), []
        return ms, []
    return _start_engage(ms, obs, p)


def _on_engage_step(ms: MachineState, obs: Observation,
                    p: EngageParams) -> tuple[MachineState, list[Action]]:
    if ms.owned and obs.mode is not None and obs.mode != p.offboard_mode \
            and _telemetry_ok(obs, p):
        return _enter(ms, State.PREEMPTED, obs.now_s, steps=(),
                      reason=f"mode_changed:{obs.mode}"), []
    if obs.command in ("disengage", "hold", "land"):
        return _begin_brake(ms, obs, p, "operator")
    for bad in ("loop_stall" if obs.stalled else None,
                None if _telemetry_ok(obs, p) else "telemetry_stale",
                None if _fresh(obs.goal_age_s, p.failsafe.goal_stale_s) else "goal_stale"):
        if bad is not None:
            return _begin_brake(ms, obs, p, bad)
    if _step_done(ms.state, obs, p, ms):
        return _advance(ms, obs, p)
    if obs.now_s - ms.since_s > p.engage.step_timeout_s:
        return _begin_brake(ms, obs, p, f"engage_failed:{ms.state.value.lower()}")
    action = _step_action(ms.state, p)
    if action is not None and (ms.last_command_s is None
                               or obs.now_s - ms.last_command_s >= p.engage.command_retry_s):
        return dataclasses.replace(ms, last_command_s=obs.now_s), [action]
    return ms, []


def _on_engaged(ms: MachineState, obs: Observation,
                p: EngageParams) -> tuple[MachineState, list[Action]]:
    telemetry_ok = _telemetry_ok(obs, p)
    external = _external_change(ms, obs, p) if telemetry_ok else None
    if external is not None:  # someone else has the vehicle: hands off, whatever else
        return _enter(ms, State.PREEMPTED, obs.now_s, reason=external), []
    if obs.stalled:  # the loop itself was stopped: what it saw before is no longer true
        return _begin_brake(ms, obs, p, "loop_stall")  # (the cause, ahead of its symptoms)
    if not telemetry_ok:
        return _begin_brake(ms, obs, p, "telemetry_stale")
    if obs.command in ("disengage", "hold"):
        return _begin_brake(ms, obs, p, "operator")
    if obs.command == "land":
        ms = _enter(ms, State.HANDOVER, obs.now_s, reason="operator",
                    handover_mode=p.land_mode)
        return dataclasses.replace(ms, last_command_s=obs.now_s), [
            Action("set_mode", mode=p.land_mode)]
    if obs.planner_error is not None:
        return _begin_brake(ms, obs, p, f"planner_error:{obs.planner_error}")
    if not _fresh(obs.goal_age_s, p.failsafe.goal_stale_s):
        return _begin_brake(ms, obs, p, "goal_stale")
    return ms, []


def _on_brake(ms: MachineState, obs: Observation,
              p: EngageParams) -> tuple[MachineState, list[Action]]:
    if _telemetry_ok(obs, p):
        external = _external_change(ms, obs, p)
        if external is not None:
            return _enter(ms, State.PREEMPTED, obs.now_s, reason=external), []
    f = p.failsafe
    limit = min(f.brake_s, f.shutdown_brake_s) if ms.shutting_down else f.brake_s
    if obs.now_s - ms.since_s >= limit:
        return _begin_handover(ms, obs, p)
    return ms, []


def _on_handover(ms: MachineState, obs: Observation,
                 p: EngageParams) -> tuple[MachineState, list[Action]]:
    target = ms.handover_mode or p.hold_mode
    done_state = State.LANDING if target == p.land_mode else State.HOLD
    if ms.shutting_down:
        done_state = State.STOPPED
    if _telemetry_ok(obs, p):
        if obs.mode == target:
            return _enter(ms, done_state, obs.now_s), []
        external = _external_change(ms, obs, p)
        if external is not None:
            return _enter(ms, State.PREEMPTED if not ms.shutting_down else State.STOPPED,
                          obs.now_s, reason=external), []
    f = p.failsafe
    limit = f.shutdown_hold_timeout_s if ms.shutting_down else f.hold_confirm_timeout_s
    if obs.now_s - ms.since_s >= limit:
        reason = f"{ms.reason or 'handover'}; {target} not confirmed"
        return _enter(ms, done_state, obs.now_s, reason=reason), []
    if ms.last_command_s is None or obs.now_s - ms.last_command_s >= min(
            p.engage.command_retry_s, 0.5):
        return dataclasses.replace(ms, last_command_s=obs.now_s), [
            Action("set_mode", mode=target)]
    return ms, []


_HANDLERS = {
    State.WAIT_AUTOPILOT: _on_wait,
    State.READY: _on_idle,
    State.HOLD: _on_idle,
    State.LANDING: _on_idle,
    State.PREEMPTED: _on_idle,
    State.MODE_SWITCH: _on_engage_step,
    State.ARMING: _on_engage_step,
    State.TAKEOFF: _on_engage_step,
    State.STREAMING: _on_engage_step,
    State.ENGAGED: _on_engaged,
    State.BRAKE: _on_brake,
    State.HANDOVER: _on_handover,
}


def transition(ms: MachineState, obs: Observation,
               p: EngageParams) -> tuple[MachineState, Decision]:
    """One tick of the machine: the new state and what to do now.

    Pure and deterministic. A shutdown (``obs.shutdown``) brakes and hands over the hold
    mode when the companion owns the vehicle, else stops at once; once ``STOPPED`` the
    decision has ``done=True``.
    """
    actions: list[Action] = []
    if ms.state == State.STOPPED:
        return ms, Decision(ms.state, Setpoint.NONE, (), ms.reason, done=True)
    if obs.shutdown and not ms.shutting_down:
        ms, actions = _begin_shutdown(ms, obs, p)
        if ms.state == State.STOPPED:
            return ms, Decision(ms.state, Setpoint.NONE, tuple(actions), ms.reason, True)
        if actions:
            return ms, Decision(ms.state, _setpoint(ms), tuple(actions), ms.reason)
    if ms.shutting_down and ms.state not in (State.BRAKE, State.HANDOVER):
        ms = _enter(ms, State.STOPPED, obs.now_s)
        return ms, Decision(ms.state, Setpoint.NONE, (), ms.reason, done=True)
    ms, more = _HANDLERS[ms.state](ms, obs, p)
    actions.extend(more)
    done = ms.state == State.STOPPED
    return ms, Decision(ms.state, Setpoint.NONE if done else _setpoint(ms), tuple(actions),
                        ms.reason, done)


class EngagementMachine:
    """A thin holder of the current :class:`MachineState` around :func:`transition`."""

    def __init__(self, params: EngageParams, now_s: float = 0.0) -> None:
        self.params = params
        self.state = MachineState(since_s=now_s, auto_pending=params.auto_engage)

    @property
    def owns_vehicle(self) -> bool:
        return owns_vehicle(self.state)

    def may_fly_field(self, obs: Observation) -> bool:
        return may_fly_field(self.state, obs, self.params)

    def step(self, obs: Observation) -> Decision:
        self.state, decision = transition(self.state, obs, self.params)
        return decision
