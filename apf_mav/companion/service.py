"""The companion daemon: Zenoh tracks -> estimates -> the field -> MAVLink setpoints.

Lifecycle (like uvicorn's): ``startup`` opens its parts (unless they were given): the Zenoh
session with the track source and the status/fleet publishers, and the MAVLink link;
``run`` ticks until the engagement machine says it is done (after a stop request);
``shutdown`` closes everything. Use it as a context manager::

    with Companion(cfg) as companion:
        companion.run()          # companion.request_stop() from a signal handler

Each tick (:meth:`Companion.tick_once`, on the scheduler's absolute deadlines) gathers the
inputs (what the track source drained, the link's telemetry snapshot, one clock reading),
runs :meth:`apf_mav.companion.tick.Tick.step` (drain -> estimate once -> plan -> machine
once -> setpoint), applies its outputs to the link (commands as non-blocking futures, the
setpoint, the heartbeat), hands them to the :class:`~apf_mav.companion.reporter.Reporter`
and, if one is attached, to a :class:`~apf_mav.companion.record.Recorder`.

The parts are seams: a :class:`Parts` with any :class:`~apf_mav.companion.sources
.TrackSource`, any link implementing the vehicle-link Protocol and any publish sinks, an
injected :class:`~apf_mav.companion.clock.Clock` and a scheduler, and the very same loop
runs offline (:mod:`apf_mav.sim.chain`).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from apf_mav.companion.clock import SYSTEM_CLOCK, Clock, ClockReading
from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.engagement import Action, State
from apf_mav.companion.loop import DeadlineScheduler, Doorbell, EarlyTicks, Scheduler, TickInfo
from apf_mav.companion.record import Recorder
from apf_mav.companion.reporter import Publish, Reporter
from apf_mav.companion.ros_parts import MergedSource, RosTrackSource, Tee
from apf_mav.companion.sources import DrainLimits, Paced, TrackSource, ZenohTrackSource
from apf_mav.companion.tick import Tick, TickInputs, TickOutputs
from apf_mav.io import zenoh_io
from apf_mav.io.mavlink import CommandResult, VehicleLink, connect_link
from apf_mav.io.ros2 import RosBridge

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Parts:
    """What the companion talks to: the track source, the vehicle link, and where the
    status (and fleet track, if published) go. The companion closes none of them when
    they were given to it; it closes what it opened itself."""

    source: TrackSource
    link: VehicleLink
    status_out: Publish
    fleet_out: Publish | None = None
    setpoint_out: SetpointTap | None = None  # each setpoint sent, also here (ROS 2)


class SetpointTap(Protocol):
    """Somewhere each sent setpoint is also published (the ROS 2 bridge's output)."""

    def publish_setpoint(self, vel_ned_m_s: np.ndarray, t_s: float) -> None: ...


def open_parts(cfg: CompanionConfig, clock: Clock, stack: contextlib.ExitStack,
               on_sample: Callable[[], None] | None = None) -> Parts:
    """Open Zenoh (session, track source, publishers) and the MAVLink link; each is
    registered on ``stack`` so closing it closes them, newest first. ``on_sample`` is
    called on Zenoh's thread after each track sample arrived (the loop's doorbell)."""
    prefix, name = cfg.zenoh.prefix, cfg.vehicle.name
    session = zenoh_io.open_session(cfg.zenoh)
    stack.callback(session.close)
    keys = [zenoh_io.key_goal(prefix, name), zenoh_io.key_obstacles(prefix)]
    if cfg.status.fleet_subscribe:
        keys.append(zenoh_io.key_fleet_all(prefix))
    limits = DrainLimits(capacity=cfg.status.subscriber_capacity)
    source: TrackSource = ZenohTrackSource(session, keys[0], keys[1:],
                                           zenoh_io.key_command(prefix, name), limits, clock,
                                           on_sample)
    stack.callback(source.close)
    status = stack.enter_context(zenoh_io.TrackPublisher(session,
                                                         zenoh_io.key_status(prefix, name)))
    fleet = (stack.enter_context(zenoh_io.TrackPublisher(
        session, zenoh_io.key_fleet_state(prefix, name))) if cfg.status.fleet_publish else None)
    status_out: Publish = status
    tap: SetpointTap | None = None
    if cfg.ros2.enabled:  # ROS 2 topics in, status and setpoints out, same session
        bridge = stack.enter_context(RosBridge(session, cfg.ros2))
        source = MergedSource((source, RosTrackSource(bridge.input, clock)))
        status_out, tap = Tee(status, bridge.output), bridge.output
    link = connect_link(cfg.mavlink)
    stack.callback(link.close)
    log.info("companion %s up: %s link %s, goal on %s, %s at %.0f Hz", name,
             cfg.mavlink.backend, cfg.mavlink.url, keys[0], cfg.vehicle.dialect,
             cfg.loop.rate_hz)
    return Parts(source, link, status_out, fleet, tap)


class Companion:
    """The daemon for one vehicle (see the module docstring).

    Parameters
    ----------
    cfg : CompanionConfig
        The validated config.
    clock : Clock
        Time for the tick and the scheduler (the system clock by default).
    parts : Parts, optional
        Given parts instead of opening Zenoh and the MAVLink link at startup.
    scheduler : Scheduler, optional
        Default: deadlines at ``loop.rate_hz`` on ``clock.monotonic``, and with
        ``loop.wake_on_sample`` early ticks for new samples (:class:`EarlyTicks`).
    recorder : Recorder, optional
        Receives every tick's (inputs, outputs).
    """

    def __init__(self, cfg: CompanionConfig, *, clock: Clock = SYSTEM_CLOCK,
                 parts: Parts | None = None, scheduler: Scheduler | None = None,
                 recorder: Recorder | None = None) -> None:
        self.cfg = cfg
        self.vehicle = cfg.vehicle.name
        self.clock = clock
        self.tick = Tick(cfg)
        self.recorder = recorder
        self._given = parts
        self._parts: Parts | None = None
        self._reporter: Reporter | None = None
        self._bell = Doorbell()
        loop = cfg.loop
        early = (EarlyTicks(loop.min_spacing_s, loop.max_rate_hz - loop.rate_hz)
                 if loop.wake_on_sample else None)
        self._scheduler = scheduler or DeadlineScheduler(loop.rate_hz, clock.monotonic,
                                                         bell=self._bell, early=early)
        self._stop = threading.Event()
        self._stack = contextlib.ExitStack()

    # ------------------------------------------------------------------ lifecycle
    def startup(self) -> None:
        """Open the parts that were not given."""
        ring = self._bell.ring if self.cfg.loop.wake_on_sample else None
        parts = self._given or open_parts(self.cfg, self.clock, self._stack, ring)
        self._parts = parts
        self._reporter = Reporter(self.cfg, parts.status_out, parts.fleet_out)

    def shutdown(self) -> None:
        """Close what startup opened (idempotent)."""
        self._stack.close()
        self._parts = None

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
        """Ask for a shutdown (safe from a signal handler: it sets a flag and rings the
        loop's doorbell, so the braking tick runs at once)."""
        self._stop.set()
        self._bell.ring_urgent()

    @property
    def state(self) -> State:
        return self.tick.machine.state.state

    @property
    def link(self) -> VehicleLink:
        return self._require().link

    def run(self, on_tick: Callable[[bool, str], None] | None = None) -> int:
        """Tick until the machine is done after a stop request; 0 on a clean stop.

        ``on_tick(met_deadline, state)`` is called after every tick (the systemd
        watchdog, :class:`apf_mav.ops.systemd.Notifier`): ``met_deadline`` = the tick
        ended before the next one was due (on the companion's clock), ``state`` = the
        engagement state's name.

        If anything escapes a tick (a bug, a second Ctrl-C), the vehicle gets a zero
        setpoint and a hold-mode request on the way out when the companion owned it.
        """
        try:
            while True:
                info = self._scheduler.wait()
                out = self.tick_once(info)
                if on_tick is not None:
                    on_tick(self.clock.monotonic() < info.deadline_s + self._scheduler.period_s,
                            out.decision.state.value)
                if out.decision.done:
                    log.info("companion %s stopped (%s)", self.vehicle,
                             out.decision.reason or "stop requested")
                    return 0
        except BaseException:
            self._emergency_release()
            raise

    # ------------------------------------------------------------------ one tick
    def tick_once(self, info: TickInfo) -> TickOutputs:
        """Gather the inputs, run the tick, apply and report its outputs."""
        parts = self._require()
        link = parts.link
        inputs = TickInputs(info=info, clock=ClockReading(info.started_s, self.clock.wall()),
                            drained=parts.source.drain(), telemetry=link.telemetry(),
                            autopilot_alive=link.autopilot_alive(),
                            shutdown=self._stop.is_set())
        outputs = self.tick.step(inputs)
        if isinstance(parts.source, Paced):  # the drain's budget follows the tick's cost
            parts.source.pace(self.clock.monotonic() - info.started_s,
                              self._scheduler.period_s)
        self._apply(link, outputs)
        if parts.setpoint_out is not None and outputs.setpoint is not None:
            parts.setpoint_out.publish_setpoint(outputs.setpoint.vel_ned_m_s,
                                                inputs.clock.wall_s)
        if self._reporter is not None:
            self._reporter.report(self.tick, inputs, outputs, lambda: link.stats)
        if self.recorder is not None:
            self.recorder.record(inputs, outputs)
        return outputs

    def _require(self) -> Parts:
        if self._parts is None:
            raise RuntimeError("Companion used before startup (use it as a context manager)")
        return self._parts

    def _apply(self, link: VehicleLink, out: TickOutputs) -> None:
        offboard = self.tick.machine.params.offboard_mode
        for a in out.actions:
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
        if out.stop_setpoints:
            # MAVSDK re-sends the last setpoint by itself: stop it, with no mode change
            # (a no-op for the pymavlink backend, which only sends what we send)
            link.stop_setpoints()
        if out.setpoint is not None:
            link.send_velocity(out.setpoint.vel_ned_m_s, out.setpoint.acc_ned_m_s2,
                               out.setpoint.yaw)
        if out.heartbeat_ok is not None:
            link.send_heartbeat(out.heartbeat_ok)

    def _emergency_release(self) -> None:
        """Best effort on an abnormal exit: zero velocity and the hold mode, if we owned it."""
        parts = self._parts
        if parts is None or not self.tick.machine.owns_vehicle:
            return
        try:
            parts.link.send_velocity(np.zeros(3), None)
            parts.link.set_mode_async(self.tick.machine.params.hold_mode)
            log.error("emergency release: zero setpoint and %s requested",
                      self.tick.machine.params.hold_mode)
        except (ValueError, RuntimeError, OSError) as exc:
            log.error("emergency release failed: %s", exc)


def _log_result(action: Action) -> Any:
    def done(fut: Future[CommandResult]) -> None:  # runs on the link's thread: log only
        res = fut.result()
        if res.accepted:
            log.info("%s%s accepted", action.kind, f" {action.mode}" if action.mode else "")
        else:
            log.warning("%s%s: %s %s", action.kind, f" {action.mode}" if action.mode else "",
                        res.result_name, res.detail)
    return done
