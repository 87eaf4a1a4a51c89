"""One tick of the companion, straight down, with every input and output explicit.

:meth:`Tick.step` maps a :class:`TickInputs` (what was drained from the track source, the
telemetry snapshot, the clock reading, the scheduler's tick, the stop flag) to a
:class:`TickOutputs` (the setpoint, the commands, the heartbeat, what the status reports)
and does no I/O, so the same tick runs online (:class:`~apf_mav.companion.service
.Companion`), offline against a simulated world and vehicle (:mod:`apf_mav.sim.chain`),
and on recorded inputs (:func:`apf_mav.companion.record.replay`), bit for bit::

    drain -> estimate once -> plan -> step the engagement machine once -> send -> report

1. **drain**: decode the drained samples (track message v1, with the estimation config's
   stamp limits), ingest them into the track table (a wall-clock step re-bases its stamps
   first; this tick's telemetry ranks threats should it be full); parse the operator's
   commands (the newest wins);
2. **estimate once**: prune the expired tracks, then one snapshot of every track predicted
   to the tick's wall time, latency compensated (stamps are measurement times): the goal,
   the obstacles (:class:`TrackView`);
3. **plan**, when the machine may fly the field on this tick's observation
   (:func:`~apf_mav.companion.engagement.may_fly_field`): the robot from telemetry
   (position extrapolated over the telemetry's age), ``Planner.step`` with
   ``loop.planner_dt_s``, and its setpoint vectors, all checked finite; a failure is the
   machine's ``planner_error``;
4. **the engagement machine**, stepped exactly once with everything above;
5. **send**: the setpoint its decision names (the plan, zero, or the climb stream;
   nothing in a state that does not own the vehicle), its commands, the heartbeat when due;
6. **report**: the outputs carry what :class:`~apf_mav.companion.reporter.Reporter`
   turns into the status and fleet messages.

Telemetry is checked where it enters, by the link. The tick's inputs may come from any
link implementation or a replayed log, so a snapshot that breaks that contract (a
non-finite position or velocity) is refused here too: the position is unusable this tick
(counted as ``rejected.telemetry``, normally 0; the machine brakes as on stale telemetry).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from apf_mav.companion.clock import ClockReading
from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.engagement import (
    Action,
    Decision,
    EngagementMachine,
    EngageParams,
    Observation,
    Setpoint,
    State,
)
from apf_mav.companion.goal_gate import GoalGate
from apf_mav.companion.intake import TrackIntake, TrackView
from apf_mav.companion.loop import Every, RateMeter, TickInfo
from apf_mav.companion.setpoints import VehicleGeometry, setpoint_vectors
from apf_mav.companion.sources import Drained
from apf_mav.companion.yaw import YawPolicy
from apf_mav.core.planner import Planner, PlannerError, PlanStep, RobotState
from apf_mav.estimation import TrackTable
from apf_mav.io import zenoh_io
from apf_mav.io.mavlink import Telemetry, YawTarget

log = logging.getLogger(__name__)

_EXTRAPOLATE_MAX_S = 0.5  # telemetry older than this is not extrapolated further


@dataclass(frozen=True, slots=True)
class TickInputs:
    """Everything one tick reads. ``clock.mono_s`` is ``info.started_s``; ``telemetry`` is
    the link's snapshot (ages as of the snapshot), ``autopilot_alive`` its heartbeat check;
    ``shutdown``: a stop was requested."""

    info: TickInfo
    clock: ClockReading
    drained: Drained
    telemetry: Telemetry | None
    autopilot_alive: bool
    shutdown: bool = False


@dataclass(frozen=True, slots=True)
class SetpointOut:
    """A velocity setpoint in local NED, m/s, with acceleration feed-forward (m/s^2) or
    None; both (3,) and finite. ``yaw``: the heading target by the ``[yaw]`` policy (None:
    the autopilot keeps its own)."""

    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray | None
    yaw: YawTarget | None = None


@dataclass(frozen=True, slots=True)
class TickOutputs:
    """Everything one tick decided.

    ``setpoint``: to send now (None: nothing); ``stop_setpoints``: the stream ended this
    tick (a backend that re-sends by itself must stop); ``heartbeat_ok``: send a heartbeat
    with this state flag (None: not due); ``plan``: the plan flown this tick;
    ``view``: the tracks as planned on; ``position_ok``: the telemetry's position was
    usable.
    """

    decision: Decision
    setpoint: SetpointOut | None
    stop_setpoints: bool
    heartbeat_ok: bool | None
    plan: PlanStep | None
    view: TrackView
    position_ok: bool

    @property
    def actions(self) -> tuple[Action, ...]:
        return self.decision.actions


class Tick:
    """The companion's tick for one vehicle (see the module docstring).

    Parameters
    ----------
    cfg : CompanionConfig
        The validated config; its sections are the machine's parameters as they are.
    """

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.vehicle = cfg.vehicle.name
        self.ndim = cfg.vehicle.ndim
        prefix = cfg.zenoh.prefix
        self.goal_key = zenoh_io.key_goal(prefix, self.vehicle)
        self.planner = Planner(cfg.planner_config, self.ndim)
        self.machine = EngagementMachine(EngageParams.from_config(cfg))
        self.intake = TrackIntake(TrackTable(cfg.estimation), self.goal_key,
                                  zenoh_io.key_fleet_state(prefix, self.vehicle),
                                  f"{prefix}/fleet/", cfg.command_authority,
                                  GoalGate(cfg.goal), cfg.ros2.goal_keys(),
                                  cfg.geodetic.geoid_height_m)
        self.yaw = YawPolicy(cfg.yaw, rover=cfg.vehicle.type == "rover")
        self.geometry = VehicleGeometry.from_config(cfg)
        self.rate = RateMeter()
        self.setpoints_sent = 0
        # a tick later than this after the previous one is a stall (SIGSTOP, swap storm)
        self.stall_after_s = cfg.failsafe.telemetry_stale_s
        self.stalls = 0  # ticks that started that late: the machine braked
        self.catchup_skipped = 0  # setpoints not re-sent within half a period of the last
        self._period_s = 1.0 / cfg.loop.rate_hz
        self._prev_start_s: float | None = None
        self._last_sent: tuple[float, Setpoint] | None = None
        self.last_plan: PlanStep | None = None  # the last plan flown
        self._heartbeat = Every(1.0 / cfg.loop.heartbeat_hz)
        self._streaming = False
        self._started = False
        self._last_state: State | None = None
        self._bad_telemetry_logged = 0

    def step(self, inp: TickInputs) -> TickOutputs:
        """One tick: drain -> estimate once -> plan -> machine once -> send -> report."""
        now = inp.clock
        if not self._started:  # the machine's clock starts with the first tick
            self.machine.state = dataclasses.replace(self.machine.state, since_s=now.mono_s)
            self._started = True
        if not inp.info.early:  # the loop's rate is that of its deadlines
            self.rate.tick(now.mono_s)
        stalled = self._stalled(inp.info)
        self.intake.observe_clocks(now.wall_s, now.mono_s)  # a wall-clock step: re-base
        tel, position_ok = inp.telemetry, self._position_ok(inp.telemetry)
        if tel is not None and position_ok:  # ranks threats should the table be full
            self.intake.table.set_vehicle(tel.pos_ned_m, tel.vel_ned_m_s)
        if tel is not None:  # the origin first: a move re-bases the global tracks
            self.intake.set_frame(tel.origin, tel.home_alt_amsl_m)
        self.intake.ingest(inp.drained.tracks)
        command = self.intake.command(inp.drained.commands)
        view = self.intake.view(now.wall_s, self.ndim)
        obs = self._observation(inp, position_ok, command)
        if stalled:
            obs = dataclasses.replace(obs, stalled=True)
        plan, field = None, None
        if tel is not None and position_ok and self.machine.may_fly_field(obs):
            plan, field, error = self._plan(tel, view, now.mono_s)
            obs = dataclasses.replace(obs, planner_error=error)
        decision = self.machine.step(obs)
        setpoint, stop = self._setpoint(decision, field, tel if position_ok else None)
        setpoint = self._paced(setpoint, decision.setpoint, now.mono_s, inp.info.early)
        setpoint = self._with_yaw(setpoint, stop, tel if position_ok else None, view,
                                  now.mono_s)
        flown = plan if decision.setpoint == Setpoint.FIELD else None
        if flown is not None:
            self.last_plan = flown
        due = self._heartbeat.due(now.mono_s)
        self._note_state(decision)
        return TickOutputs(decision, setpoint, stop, (decision.reason is None) if due else None,
                           flown, view, position_ok)

    # ------------------------------------------------------------------ stages
    def _stalled(self, info: TickInfo) -> bool:
        """This tick started more than ``stall_after_s`` after the previous one: the
        process was stopped (SIGSTOP, a swap storm), and what the machine saw before the
        gap is no longer true. Counted and logged; the machine brakes if it flies."""
        prev, self._prev_start_s = self._prev_start_s, info.started_s
        if prev is None or info.started_s - prev <= self.stall_after_s:
            return False
        self.stalls += 1
        log.warning("loop stalled %.3f s between two ticks (limit failsafe.telemetry_stale_s "
                    "= %g s; %d so far)", info.started_s - prev, self.stall_after_s,
                    self.stalls)
        return True

    def _paced(self, out: SetpointOut | None, kind: Setpoint, now_m: float,
               early: bool = False) -> SetpointOut | None:
        """No burst: a setpoint of the same kind as the last one paced, sent less than half
        a period ago, is not sent again (a catch-up tick run at once after a late one); a
        change of kind (a brake) always goes out at once. An early tick's field setpoint (a
        new sample's plan, between deadlines) always goes out: the scheduler keeps those
        ``loop.min_spacing_s`` apart and within ``loop.max_rate_hz``; an early tick's other
        setpoints (zero, climb) carry nothing new and are paced like any other."""
        if out is None:
            return None
        if early and kind == Setpoint.FIELD:
            self.setpoints_sent += 1
            return out
        last = self._last_sent
        if last is not None and last[1] == kind and now_m - last[0] < 0.5 * self._period_s:
            self.catchup_skipped += 1
            return None
        self._last_sent = (now_m, kind)
        self.setpoints_sent += 1
        return out

    def _position_ok(self, tel: Telemetry | None) -> bool:
        if tel is None:
            return False
        if np.all(np.isfinite(tel.pos_ned_m)) and np.all(np.isfinite(tel.vel_ned_m_s)):
            return True
        self.intake.rejected["telemetry"] += 1
        self._bad_telemetry_logged += 1
        if self._bad_telemetry_logged <= 10 or self._bad_telemetry_logged % 100 == 0:
            log.warning("telemetry position not usable (%d so far): pos %s vel %s",
                        self.intake.rejected["telemetry"], tel.pos_ned_m.tolist(),
                        tel.vel_ned_m_s.tolist())
        return False

    def _plan(self, tel: Telemetry, view: TrackView, now_m: float,
              ) -> tuple[PlanStep | None, SetpointOut | None, str | None]:
        """This tick's plan and its field setpoint, or the reason there is none."""
        if view.goal is None:
            return None, None, "no_goal"
        if self.machine.state.state != State.ENGAGED:
            self.planner.reset()  # a new engagement: forget eq. (5)'s acceleration
        n = self.ndim
        # latency compensation: extrapolate the telemetry to now with its velocity
        pos = tel.pos_ned_m + tel.vel_ned_m_s * min(tel.position_age_s, _EXTRAPOLATE_MAX_S)
        try:
            # validated where they entered (codec, table, link; the position above is
            # checked finite): the planner's trusted entry (issue 13 item 1)
            plan = self.planner.step_trusted(RobotState(pos[:n], tel.vel_ned_m_s[:n]),
                                             view.goal, view.obstacles, now_m,
                                             self.cfg.loop.planner_dt_s)
        except PlannerError as exc:
            log.error("planner error: %s", exc)
            return None, None, "planner"
        try:
            out = setpoint_vectors(Setpoint.FIELD, plan, tel.pos_ned_m, self.geometry)
        except ValueError as exc:
            log.error("field setpoint not usable: %s", exc)
            return None, None, "non_finite"
        if out is None:
            return None, None, "non_finite"
        return plan, SetpointOut(out[0], out[1]), None

    def _observation(self, inp: TickInputs, position_ok: bool,
                     command: str | None) -> Observation:
        goal_age = self.intake.goal_age_s(inp.clock.wall_s)
        tel = inp.telemetry
        if tel is None:
            return Observation(now_s=inp.clock.mono_s, goal_age_s=goal_age, command=command,
                               shutdown=inp.shutdown)
        age = tel.position_age_s if (inp.autopilot_alive and position_ok) else math.inf
        return Observation(now_s=inp.clock.mono_s, telemetry_age_s=age, dialect=tel.dialect,
                           vehicle_type=tel.vehicle, armed=tel.armed, mode=tel.mode,
                           landed=tel.landed,
                           altitude_m=-float(tel.pos_ned_m[2]) if position_ok else None,
                           goal_age_s=goal_age, command=command, shutdown=inp.shutdown)

    def _setpoint(self, decision: Decision, field: SetpointOut | None,
                  tel: Telemetry | None) -> tuple[SetpointOut | None, bool]:
        """What to send for the decision, and whether the stream just ended."""
        if decision.setpoint == Setpoint.NONE:
            ended, self._streaming = self._streaming, False
            return None, ended
        self._streaming = True
        if decision.setpoint == Setpoint.FIELD:
            if field is None:  # the machine flies the field only on a usable plan
                raise RuntimeError("engagement machine chose the field without a plan")
            out = field
        else:
            pos = tel.pos_ned_m if tel is not None else np.zeros(3)
            vectors = setpoint_vectors(decision.setpoint, None, pos, self.geometry)
            if vectors is None:
                raise RuntimeError(f"no vectors for setpoint {decision.setpoint}")
            out = SetpointOut(vectors[0], vectors[1])
        return out, False

    def _with_yaw(self, out: SetpointOut | None, stopped: bool, tel: Telemetry | None,
                  view: TrackView, now_m: float) -> SetpointOut | None:
        """The setpoint with its ``[yaw]`` heading (the stream's end resets the policy)."""
        if out is None:
            if stopped:
                self.yaw.release()
            return out
        pos = tel.pos_ned_m if tel is not None else np.zeros(3)
        target = self.yaw.target(now_m, tel.yaw_rad if tel is not None else None, pos,
                                 view.goal_pos_ned_m, out.vel_ned_m_s)
        return out if target is None else dataclasses.replace(out, yaw=target)

    def _note_state(self, decision: Decision) -> None:
        if decision.state != self._last_state:
            level = logging.WARNING if decision.state in (
                State.BRAKE, State.PREEMPTED) else logging.INFO
            log.log(level, "state %s -> %s%s", self._last_state.value if self._last_state
                    else "-", decision.state.value,
                    f" ({decision.reason})" if decision.reason else "")
            self._last_state = decision.state

    def shown_plan(self, out: TickOutputs) -> PlanStep | None:
        """The plan the status shows: this tick's, else the last one flown while the
        companion still owns the vehicle (braking after it, say)."""
        if out.plan is not None:
            return out.plan
        return self.last_plan if self.machine.owns_vehicle else None
