"""The companion daemon: Zenoh tracks -> estimates -> the field -> MAVLink setpoints.

Lifecycle (like uvicorn's): ``startup`` opens the Zenoh session, its subscribers and
publishers and the MAVLink link; ``run`` ticks the loop at a fixed rate until the
engagement machine says it is done (after a stop request); ``shutdown`` closes everything.
Use it as a context manager::

    with Companion(cfg) as companion:
        companion.run()          # companion.request_stop() from a signal handler

One tick (:meth:`Companion.tick`), every ``1 / loop.rate_hz`` seconds on absolute deadlines:

1. drain the Zenoh ring buffers, decode each sample (track message v1), ingest the
   measurements into the :class:`~apf_mav.estimation.TrackTable`;
2. predict every track to *now* (latency compensated: the tracks' stamps are their
   measurement times); the goal is this vehicle's goal-key track, the obstacles are the
   world's obstacle tracks and the other vehicles' fleet states;
3. the robot state from telemetry: position extrapolated over the telemetry's age with
   its velocity, the acceleration is the planner's own (eq. 5, kept inside the planner);
4. while ENGAGED, ``Planner.step``; its output is checked finite;
5. the engagement machine decides (:mod:`apf_mav.companion.engagement`): commands to send
   (non-blocking) and which setpoint to stream;
6. the setpoint is sent at once (velocity, with acceleration feed-forward where the
   dialect takes it); nothing is sent in states that do not own the vehicle;
7. heartbeat (MAV_TYPE_ONBOARD_CONTROLLER, from this loop, ~1 Hz), our own state on
   ``apf/fleet/<vehicle>/state``, the status JSON on ``apf/<vehicle>/status`` (~1 Hz).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from types import TracebackType
from typing import Any

import numpy as np

from apf_mav.companion.commands import parse_command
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
from apf_mav.companion.loop import DeadlineScheduler, Every, RateMeter, TickInfo
from apf_mav.companion.status import (
    StatusInputs,
    VehicleGeometry,
    setpoint_vectors,
    status_message,
)
from apf_mav.core.planner import Planner, PlannerError, PlanStep, RobotState
from apf_mav.estimation import TrackEstimate, TrackTable
from apf_mav.estimation.convert import to_obstacles, to_target
from apf_mav.io import zenoh_io
from apf_mav.io.codec import CodecLimits, decode, encode_track
from apf_mav.io.mavlink import CommandResult, Telemetry, VehicleLink, connect_link

log = logging.getLogger(__name__)

_OWNING = (State.ENGAGED, State.BRAKE, State.HANDOVER)


def engage_params(cfg: CompanionConfig) -> EngageParams:
    """The engagement machine's parameters from the config."""
    base = EngageParams.for_vehicle(cfg.vehicle.dialect, cfg.vehicle.type,
                                    auto_engage=cfg.engage.mode == "auto")
    e, f = cfg.engage, cfg.failsafe
    return dataclasses.replace(
        base, takeoff_altitude_m=e.takeoff_altitude_m,
        takeoff_tolerance_m=e.takeoff_tolerance_m,
        stream_before_mode_s=e.stream_before_mode_s, step_timeout_s=e.step_timeout_s,
        command_retry_s=e.command_retry_s, goal_stale_s=f.goal_stale_s,
        telemetry_stale_s=f.telemetry_stale_s, brake_s=f.brake_s,
        hold_confirm_timeout_s=f.hold_confirm_timeout_s, after_brake=f.after_brake,
        shutdown_brake_s=f.shutdown_brake_s, shutdown_hold_timeout_s=f.shutdown_hold_timeout_s,
        px4_offboard_takeoff=e.px4_takeoff == "offboard")


class TrackInput:
    """Zenoh samples -> codec -> track table, with the key/role policy and counters.

    Goal tracks are accepted only on this vehicle's goal key; fleet keys carry obstacles
    only and our own fleet key is ignored. ``last_goal_s`` is the stamp (UNIX s) of the
    newest goal measurement the table accepted.
    """

    def __init__(self, table: TrackTable, goal_key: str, own_fleet_key: str,
                 fleet_prefix: str) -> None:
        self.table = table
        self.goal_key = goal_key
        self.own_fleet_key = own_fleet_key
        self.fleet_prefix = fleet_prefix
        # the config's skew budget and max age reach the codec (issue 12 item 9)
        self.limits = CodecLimits.for_estimation(table.config)
        self.rejected: dict[str, int] = {"codec": 0, "role": 0, "table": 0}
        self.last_goal_s: float | None = None
        self._logged = 0

    def is_fleet(self, key: str | None) -> bool:
        return key is not None and key.startswith(self.fleet_prefix)

    def ingest(self, received: list[tuple[str, bytes, float]]) -> None:
        for key, payload, recv_s in received:
            if key == self.own_fleet_key:
                continue
            for d in decode(payload, recv_s, self.limits, source_key=key):
                m = d.measurement
                if m is None:
                    self._reject("codec", key, d.reason or "rejected")
                    continue
                if m.role == "goal" and key != self.goal_key:
                    self._reject("role", key, "goal tracks are taken only from "
                                 f"{self.goal_key}")
                    continue
                accepted, reason = self.table.ingest(m, recv_s)
                if not accepted:
                    self._reject("table", key, reason or "not accepted")
                elif m.role == "goal":
                    # the goal's age is that of its newest measurement (its stamp), so a
                    # stale goal brakes within goal_stale_s + one tick of its last sample
                    self.last_goal_s = max(self.last_goal_s or -math.inf, m.stamp_s)

    def _reject(self, kind: str, key: str, reason: str) -> None:
        self.rejected[kind] += 1
        self._logged += 1
        if self._logged <= 10 or self._logged % 100 == 0:
            log.warning("track on %s not used (%s, %d so far): %s", key, kind,
                        sum(self.rejected.values()), reason)


class Companion:
    """The daemon for one vehicle (see the module docstring).

    Parameters
    ----------
    cfg : CompanionConfig
        The validated config.
    """

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.vehicle = cfg.vehicle.name
        prefix = cfg.zenoh.prefix
        self.keys = {
            "goal": zenoh_io.key_goal(prefix, self.vehicle),
            "obstacles": zenoh_io.key_obstacles(prefix),
            "fleet_all": zenoh_io.key_fleet_all(prefix),
            "fleet_own": zenoh_io.key_fleet_state(prefix, self.vehicle),
            "status": zenoh_io.key_status(prefix, self.vehicle),
            "command": zenoh_io.key_command(prefix, self.vehicle),
        }
        self._stop = threading.Event()
        self._stack = contextlib.ExitStack()
        self._link: VehicleLink | None = None
        self._pc = cfg.planner_config
        self._ndim = cfg.vehicle.ndim
        self._planner = Planner(self._pc, self._ndim)
        self._machine = EngagementMachine(engage_params(cfg), now_s=time.monotonic())
        self._input = TrackInput(TrackTable(cfg.estimation), self.keys["goal"],
                                 self.keys["fleet_own"], f"{prefix}/fleet/")
        self._geom = VehicleGeometry(
            ndim=self._ndim, multicopter=cfg.vehicle.type == "multicopter",
            hold_alt_m=cfg.engage.takeoff_altitude_m,
            altitude_gain_1_s=cfg.loop.altitude_gain_1_s,
            max_climb_m_s=cfg.loop.max_climb_m_s,
            accel_feedforward=cfg.loop.accel_feedforward and not (
                cfg.vehicle.dialect == "ardupilot" and cfg.vehicle.type == "rover"))
        self._heartbeat = Every(1.0 / cfg.loop.heartbeat_hz)
        self._status_due = Every(1.0 / cfg.status.rate_hz)
        self._fleet_due = Every(1.0 / cfg.status.fleet_rate_hz)
        self._rate = RateMeter()
        self._scheduler = DeadlineScheduler(cfg.loop.rate_hz)
        self._last_state: State | None = None
        self._last_plan: PlanStep | None = None
        self._setpoints_sent = 0
        self._streaming = False

    # ------------------------------------------------------------------ lifecycle
    def startup(self) -> None:
        """Open Zenoh (session, subscribers, publishers) and the MAVLink link."""
        cfg = self.cfg
        session = zenoh_io.open_session(cfg.zenoh)
        self._stack.callback(session.close)
        keys = [self.keys["goal"], self.keys["obstacles"]]
        if cfg.status.fleet_subscribe:
            keys.append(self.keys["fleet_all"])
        self._tracks = self._stack.enter_context(
            zenoh_io.TrackSubscriber(session, keys, cfg.status.subscriber_capacity))
        self._commands = self._stack.enter_context(
            zenoh_io.TrackSubscriber(session, [self.keys["command"]], 16))
        self._status_pub = self._stack.enter_context(
            zenoh_io.TrackPublisher(session, self.keys["status"]))
        self._fleet_pub = (self._stack.enter_context(
            zenoh_io.TrackPublisher(session, self.keys["fleet_own"]))
            if cfg.status.fleet_publish else None)
        link = connect_link(cfg.mavlink)
        self._stack.callback(link.close)
        self._link = link
        log.info("companion %s up: %s link %s, goal on %s, %s at %.0f Hz", self.vehicle,
                 cfg.mavlink.backend, cfg.mavlink.url, self.keys["goal"], cfg.vehicle.dialect,
                 cfg.loop.rate_hz)

    def shutdown(self) -> None:
        """Close the link and the Zenoh session (idempotent)."""
        self._stack.close()
        self._link = None

    def __enter__(self) -> Companion:
        try:
            self.startup()
        except BaseException:
            self.shutdown()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.shutdown()

    def request_stop(self) -> None:
        """Ask for a shutdown (safe from a signal handler: it only sets a flag)."""
        self._stop.set()

    @property
    def state(self) -> State:
        return self._machine.state.state

    def run(self, on_tick: Callable[[bool, str], None] | None = None) -> int:
        """Tick until the machine is done after a stop request; 0 on a clean stop.

        ``on_tick(met_deadline, state)`` is called after every tick (the systemd
        watchdog, :class:`apf_mav.ops.systemd.Notifier`): ``met_deadline`` = the tick
        ended before the next one was due, ``state`` = the engagement state's name.

        If anything escapes a tick (a bug, a second Ctrl-C), the vehicle gets a zero
        setpoint and a hold-mode request on the way out when the companion owned it.
        """
        try:
            while True:
                info = self._scheduler.wait()
                decision = self.tick(info)
                if on_tick is not None:
                    on_tick(time.monotonic() < info.deadline_s + self._scheduler.period_s,
                            decision.state.value)
                if decision.done:
                    log.info("companion %s stopped (%s)", self.vehicle,
                             decision.reason or "stop requested")
                    return 0
        except BaseException:
            self._emergency_release()
            raise

    # ------------------------------------------------------------------ the tick
    def tick(self, info: TickInfo) -> Decision:
        """One loop iteration (see the module docstring)."""
        link = self._require_link()
        now_m, now_w = info.started_s, time.time()
        self._rate.tick(now_m)
        step = self._input.table.observe_clocks(now_w, now_m)  # wall-clock step: re-base
        if step and self._input.last_goal_s is not None:
            self._input.last_goal_s += step
        self._input.ingest(self._tracks.drain())
        command = self._drain_commands()
        estimates = self._input.table.estimates(now_w)
        goal = _newest_goal(estimates, self.keys["goal"])
        obstacles = [e for e in estimates if e.role == "obstacle"]
        tel = link.telemetry()
        if tel is not None:  # ranks threats when the table is full (next tick's ingest)
            self._input.table.set_vehicle(tel.pos_ned_m, tel.vel_ned_m_s)
        plan, error = None, None
        if self._machine.state.state == State.ENGAGED:
            plan, error = self._plan(tel, goal, obstacles, now_m)
        obs = self._observation(now_m, now_w, tel, error, command)
        decision = self._machine.step(obs)
        if decision.setpoint == Setpoint.FIELD and plan is None:
            if self._last_state != State.ENGAGED:
                self._planner.reset()  # a new engagement: forget eq. (5)'s acceleration
            plan, error = self._plan(tel, goal, obstacles, now_m)
            if error is not None:
                decision = self._machine.step(dataclasses.replace(obs, planner_error=error))
        self._act(decision.actions)
        decision = self._send_setpoint(decision, obs, plan, tel)
        self._periodic(now_m, now_w, decision, tel, goal, obstacles, plan)
        self._note_state(decision)
        return decision

    def _require_link(self) -> VehicleLink:
        if self._link is None:
            raise RuntimeError("Companion.tick before startup (use it as a context manager)")
        return self._link

    def _drain_commands(self) -> str | None:
        command = None
        for key, payload, _ in self._commands.drain():
            parsed = parse_command(payload)
            if parsed is None:
                self._input.rejected.setdefault("command", 0)
                self._input.rejected["command"] += 1
                log.warning("ignored operator message on %s: %r (expected "
                            "{\"command\": \"engage|disengage|hold|land\"})", key, payload[:80])
                continue
            log.info("operator command: %s", parsed)
            command = parsed  # the newest wins
        return command

    def _observation(self, now_m: float, now_w: float, tel: Telemetry | None,
                     error: str | None, command: str | None) -> Observation:
        last_goal = self._input.last_goal_s
        goal_age = None if last_goal is None else max(0.0, now_w - last_goal)
        if tel is None:
            return Observation(now_s=now_m, goal_age_s=goal_age, planner_error=error,
                               command=command, shutdown=self._stop.is_set())
        link = self._require_link()
        age = tel.position_age_s if link.autopilot_alive() else math.inf
        return Observation(now_s=now_m, telemetry_age_s=age, dialect=tel.dialect,
                           vehicle_type=tel.vehicle, armed=tel.armed, mode=tel.mode,
                           landed=tel.landed, altitude_m=-float(tel.pos_ned_m[2]),
                           goal_age_s=goal_age, planner_error=error, command=command,
                           shutdown=self._stop.is_set())

    def _plan(self, tel: Telemetry | None, goal: TrackEstimate | None,
              obstacles: list[TrackEstimate], now_m: float) -> tuple[PlanStep | None,
                                                                      str | None]:
        """This tick's plan, or (None, reason) when it cannot or must not be used."""
        if tel is None or goal is None:
            return None, None  # the machine brakes on stale telemetry / goal itself
        n = self._ndim
        # latency compensation: extrapolate the telemetry to now with its velocity
        pos = tel.pos_ned_m + tel.vel_ned_m_s * min(tel.position_age_s, 0.5)
        robot = RobotState(pos[:n], tel.vel_ned_m_s[:n])
        try:
            plan = self._planner.step(robot, to_target(goal, n), to_obstacles(obstacles, n),
                                      now_m, self.cfg.loop.planner_dt_s)
        except PlannerError as exc:
            log.error("planner error, braking: %s", exc)
            return None, "planner"
        if not (np.all(np.isfinite(plan.vel_cmd_m_s)) and np.all(np.isfinite(plan.acc_cmd_m_s2))):
            return None, "non_finite"
        self._last_plan = plan
        return plan, None

    def _act(self, actions: tuple[Action, ...]) -> None:
        link = self._require_link()
        offboard = self._machine.params.offboard_mode
        for a in actions:
            fut: Future[CommandResult]
            if a.kind == "arm":
                fut = link.arm_async()
            elif a.kind == "takeoff":
                fut = link.takeoff_async(float(a.altitude_m or 0.0))
            elif a.kind == "land":
                fut = link.land_async()
            elif a.mode == offboard:
                fut = link.offboard_start_async()
            else:
                fut = link.set_mode_async(str(a.mode))
            log.info("command: %s%s", a.kind, f" {a.mode}" if a.mode else "")
            fut.add_done_callback(_log_result(a))

    def _send_setpoint(self, decision: Decision, obs: Observation, plan: PlanStep | None,
                       tel: Telemetry | None) -> Decision:
        if decision.setpoint == Setpoint.NONE:
            if self._streaming:
                self._streaming = False
                # MAVSDK re-sends the last setpoint by itself: stop it, with no mode change
                # (a no-op for the pymavlink backend, which only sends what we send)
                self._require_link().stop_setpoints()
            return decision
        self._streaming = True
        pos = tel.pos_ned_m if tel is not None else np.zeros(3)
        try:
            out = setpoint_vectors(decision.setpoint, plan, pos, self._geom)
        except ValueError as exc:
            log.error("no usable setpoint this tick, braking: %s", exc)
            decision = self._machine.step(dataclasses.replace(obs, planner_error="setpoint"))
            out = setpoint_vectors(decision.setpoint, None, pos, self._geom) \
                if decision.setpoint != Setpoint.FIELD else (np.zeros(3), None)
        if out is not None:
            self._require_link().send_velocity(out[0], out[1])
            self._setpoints_sent += 1
        return decision

    def _periodic(self, now_m: float, now_w: float, decision: Decision,
                  tel: Telemetry | None, goal: TrackEstimate | None,
                  obstacles: list[TrackEstimate], plan: PlanStep | None) -> None:
        link = self._require_link()
        if self._heartbeat.due(now_m):
            link.send_heartbeat(decision.reason is None)
        fresh = tel is not None and tel.position_age_s <= self.cfg.failsafe.telemetry_stale_s
        if self._fleet_pub is not None and fresh and tel is not None \
                and self._fleet_due.due(now_m):
            self._fleet_pub.put(encode_track(
                id=self.vehicle, role="obstacle", position=tel.pos_ned_m,
                velocity=tel.vel_ned_m_s, stamp=now_w - tel.position_age_s,
                shape={"type": "sphere", "radius": self._pc.robot_radius_m}))
        if self._status_due.due(now_m):
            self._status_pub.put(status_message(self._status(now_m, now_w, decision, tel,
                                                             goal, obstacles, plan)))

    def _status(self, now_m: float, now_w: float, decision: Decision, tel: Telemetry | None,
                goal: TrackEstimate | None, obstacles: list[TrackEstimate],
                plan: PlanStep | None) -> StatusInputs:
        n = self._ndim
        fleet = sum(1 for e in obstacles if self._input.is_fleet(e.source_key))
        dist = None
        if tel is not None and goal is not None:
            dist = float(np.linalg.norm(tel.pos_ned_m[:n] - goal.pos_ned_m[:n]))
        last_goal = self._input.last_goal_s
        shown = plan or (self._last_plan if decision.state in _OWNING else None)
        return StatusInputs(
            vehicle=self.vehicle, stamp_s=now_w, state=decision.state.value,
            # wall time of the state change, from the tick's own (monotonic, wall) pair
            state_since_s=now_w - (now_m - self._machine.state.since_s),
            failsafe_reason=decision.reason, mode=tel.mode if tel else None,
            armed=bool(tel.armed) if tel else False, target_rate_hz=self.cfg.loop.rate_hz,
            measured_rate_hz=self._rate.rate_hz(), ticks=self._scheduler.index,
            overruns=self._scheduler.overruns, skipped=self._scheduler.skipped,
            goal_tracks=sum(1 for e in self._input.table.estimates(now_w) if e.role == "goal"),
            obstacle_tracks=len(obstacles) - fleet, fleet_tracks=fleet,
            rejected=dict(self._input.rejected), estimation=dict(self._input.table.counters),
            goal_age_s=None if last_goal is None else now_w - last_goal,
            distance_to_goal_m=dist,
            min_clearance_m=shown.min_clearance_m if shown is not None else None,
            setpoints_sent=self._setpoints_sent,
            position_ned_m=[round(float(x), 3) for x in tel.pos_ned_m] if tel else None,
            velocity_ned_m_s=[round(float(x), 3) for x in tel.vel_ned_m_s] if tel else None,
            planner_mode=shown.mode if shown is not None else None,
            link=_link_counts(self._require_link()))

    def _note_state(self, decision: Decision) -> None:
        if decision.state != self._last_state:
            level = logging.WARNING if decision.state in (
                State.BRAKE, State.PREEMPTED) else logging.INFO
            log.log(level, "state %s -> %s%s", self._last_state.value if self._last_state
                    else "-", decision.state.value,
                    f" ({decision.reason})" if decision.reason else "")
            self._last_state = decision.state

    def _emergency_release(self) -> None:
        """Best effort on an abnormal exit: zero velocity and the hold mode, if we owned it."""
        link = self._link
        if link is None or self._machine.state.state not in _OWNING:
            return
        try:
            link.send_velocity(np.zeros(3), None)
            link.set_mode_async(self._machine.params.hold_mode)
        except (ValueError, RuntimeError, OSError) as exc:
            log.error("emergency release failed: %s", exc)


def _link_counts(link: VehicleLink) -> dict[str, int]:
    return link.stats.as_dict()  # every counter, hostile-input reasons included


def _newest_goal(estimates: list[TrackEstimate], goal_key: str) -> TrackEstimate | None:
    goals = [e for e in estimates if e.role == "goal" and e.source_key == goal_key]
    return min(goals, key=lambda e: e.age_s) if goals else None


def _log_result(action: Action) -> Any:
    def done(fut: Future[CommandResult]) -> None:  # runs on the link's thread: log only
        res = fut.result()
        if res.accepted:
            log.info("%s%s accepted", action.kind, f" {action.mode}" if action.mode else "")
        else:
            log.warning("%s%s: %s %s", action.kind, f" {action.mode}" if action.mode else "",
                        res.result_name, res.detail)
    return done
