"""A simulated vehicle link: the companion's link interface on the mock's own flight logic.

:class:`SimulatedVehicleLink` is an ``apf_mav.io.mavlink.VehicleLink``: it offers
(telemetry, setpoints, commands with futures, stats, close), with no sockets and no
threads: time moves only when the caller calls :meth:`advance`. Behind it runs what runs
behind the UDP mock (``sitl.autopilot.MockAutopilot``), not a copy of it:

- the same :class:`~sitl.flight.FlightLogic` with the same rules classes
  (``sitl/rules_px4.py``, ``sitl/rules_ardupilot.py``) and velocity loops
  (``sitl/vehicle_loops.py``), stepped at ``config.rate_hz`` on the same fixed grid;
- the same command dispatch (``sitl.commands.flight_command``) and telemetry schedule
  (``sitl.streams.StreamSchedule``, HEARTBEAT 1 Hz, LOCAL_POSITION_NED 30 Hz, ...), so
  the link hears mode and position as late as over UDP;
- the same failsafes (PX4 offboard loss after COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT);
- the same link faults, seeded as the mock seeds them: each setpoint and command
  (inbound) and each telemetry message and ACK (outbound) may be lost, delayed or
  duplicated per ``config.faults``.

The link side behaves as the pymavlink backend does: commands are COMMAND_LONGs with its
params (PX4 DO_SET_MODE main/sub, NAV_TAKEOFF param7 AMSL), resent after
``settings.command_timeout_s`` up to ``command_retries`` times, a second command with the
same id supersedes the first; mode-based commands before the first HEARTBEAT resolve at
once with ``result=None``; acceleration is never sent to an ArduPilot rover. Every
``*_async`` future resolves on a later :meth:`advance` (or at once); the blocking forms
advance the clock themselves until theirs resolves. Deterministic for a seed.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import Self

import numpy as np

from apf_mav.io.mavlink import protocol as modes
from apf_mav.io.mavlink.interfaces import VehicleLink
from apf_mav.io.mavlink.protocol import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_TAKEOFF,
    accel_allowed,
)
from apf_mav.io.mavlink.settings import LinkSettings
from apf_mav.io.mavlink.types import (
    CommandResult,
    LinkStats,
    Telemetry,
    YawTarget,
    check_vector,
    resolved_future,
)
from sitl import commands as cmd
from sitl.autopilot_config import AutopilotConfig
from sitl.dynamics import VehicleState
from sitl.faults import DelayLine, FaultInjector
from sitl.flight import FlightLogic, Truth
from sitl.params import ParamStore
from sitl.simlink_parts import (
    Ack,
    Command,
    Heard,
    MonotonicClock,
    MovableClock,
    OwnClock,
    PendingCommands,
    Setpoint,
    Stream,
)
from sitl.streams import StreamSchedule
from sitl.telemetry import Snapshot, geo_fields

__all__ = ["MonotonicClock", "MovableClock", "SimulatedVehicleLink"]

_NAN3 = np.full(3, math.nan)
_MAV_TYPE = {"multicopter": 2, "rover": 10}  # MAV_TYPE_QUADROTOR, MAV_TYPE_GROUND_ROVER


class SimulatedVehicleLink(VehicleLink):
    """A vehicle link to a simulated autopilot (see the module docstring).

    Parameters
    ----------
    config
        The autopilot (dialect, vehicle, parameters, rate, streams, dynamics, faults);
        its ``links`` are not used.
    initial_position_ned
        Start position as for the mock (a multicopter above ground starts armed, holding).
    seed
        Seeds the gusts and the faults exactly as ``MockAutopilot(seed=...)`` does.
    settings
        The link's own settings (command timeout and retries, heartbeat timeout).
    start_s
        The own clock's start value (seconds), when no ``clock`` is given.
    clock
        An injected clock (``monotonic()`` seconds, e.g. the companion's ``ManualClock``)
        that its owner moves: :meth:`advance` then steps the vehicle up to the clock's
        reading (``dt_s`` is the owner's step, for the record), and the blocking forms
        move it with its ``advance(dt_s)`` if it has one. Without one the link keeps its
        own clock, moved by :meth:`advance`. Telemetry times are on this clock.
    """

    def __init__(self, config: AutopilotConfig, *, initial_position_ned: object | None = None,
                 seed: int = 0, settings: LinkSettings | None = None,
                 start_s: float = 0.0, clock: MonotonicClock | None = None) -> None:
        self.config = config
        self.settings = settings or LinkSettings.model_validate({})
        self.params = ParamStore(config.dialect, config.vehicle, config.params)
        start = VehicleState.at_rest((0.0, 0.0, 0.0) if initial_position_ned is None
                                     else initial_position_ned)
        self._logic = FlightLogic(config, self.params, start, seed=seed)
        self._rules = self._logic.rules
        fseed = (seed * 1_000_003 + config.faults.seed) & 0xFFFFFFFF
        self._fault_up = FaultInjector(config.faults.for_inbound(), fseed)
        self._fault_down = FaultInjector(config.faults.for_outbound(), fseed + 1)
        self._up: DelayLine[Setpoint | Command] = DelayLine()
        self._down: DelayLine[Ack | Stream] = DelayLine()
        self._streams = StreamSchedule(config.initial_stream_rates_hz(), config.rate_hz)
        self._dt = 1.0 / config.rate_hz
        own = OwnClock(start_s)
        self._own_clock = own if clock is None else None
        self._clock: MonotonicClock = own if clock is None else clock
        self._t0 = self._clock.monotonic()
        self._now = self._t0
        self._ticks = 0
        self._heard = Heard()
        self._commands = PendingCommands()
        self._counts = dict.fromkeys(("sent", "received", "setpoints_sent", "heartbeats_sent",
                                      "commands_sent", "command_timeouts"), 0)
        self._closed = False
        self.statustexts: list[tuple[float, str]] = []  # (time, text), the last 100

    # ------------------------------------------------------------------ the clock
    @property
    def now_s(self) -> float:
        return self._now

    def advance(self, dt_s: float) -> None:
        """Move the own clock by ``dt_s`` seconds (an injected clock has been moved by its
        owner), then deliver what falls due up to the clock's time, in time order, and
        step the vehicle on its physics grid."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"advance: dt_s must be finite and >= 0, got {dt_s!r}")
        if self._own_clock is not None:
            self._own_clock.advance(dt_s)
        self._run_to(self._clock.monotonic())

    def _step_clock(self) -> None:
        """One physics step of time, for the blocking forms (they move the clock)."""
        if self._own_clock is not None:
            self.advance(self._dt)
        elif isinstance(self._clock, MovableClock):
            self._clock.advance(self._dt)
            self._run_to(self._clock.monotonic())
        else:
            raise RuntimeError("the blocking forms need a clock they can move; with this "
                               "clock use the *_async forms and advance()")

    def _run_to(self, target: float) -> None:
        if target < self._now:
            raise ValueError(f"the clock went back: {target} < {self._now}")
        while True:
            t_tick = self._t0 + (self._ticks + 1) * self._dt
            t_next = min(t_tick, self._up.next_due_s() or math.inf,
                         self._down.next_due_s() or math.inf)
            if t_next > target + 1e-12:
                break
            self._now = max(self._now, min(t_next, target))
            self._deliver_up()
            self._deliver_down()
            if t_tick <= self._now + 1e-12:
                self._tick()
        self._now = target

    def _tick(self) -> None:
        self._ticks += 1
        tick_s = self._t0 + self._ticks * self._dt
        self._logic.step(self._dt, tick_s - self._t0)
        for _, text in self._logic.statustexts:
            self.statustexts.append((tick_s, text))
        self._logic.statustexts.clear()
        del self.statustexts[:-100]
        due = self._streams.due(tick_s - self._t0)
        if due:
            snap = self._snapshot(tick_s - self._t0)
            for name in due:
                self._downlink(Stream(name, snap))
        self._poll_commands()

    def _snapshot(self, time_s: float) -> Snapshot:
        lg, s = self._logic, self._logic.state
        return Snapshot(time_s, self._rules.autopilot_id, lg.vehicle, lg.mode, lg.custom_mode,
                        lg.behaviour, self._rules.manual_input(lg.mode), lg.armed,
                        lg.landed_state(), s.pos_ned_m.copy(), s.vel_ned_m_s.copy(),
                        s.acc_ned_m_s2.copy(), s.yaw_rad,
                        **geo_fields(lg.geo))  # type: ignore[arg-type]

    # ------------------------------------------------------------------ the wire
    def _uplink(self, item: Setpoint | Command) -> None:
        self._counts["sent"] += 1
        for when in self._fault_up.deliveries(self._now):
            self._up.push(when, item)
        self._deliver_up()

    def _downlink(self, item: Ack | Stream) -> None:
        for when in self._fault_down.deliveries(self._now):
            self._down.push(when, item)

    def _deliver_up(self) -> None:
        t = self._now - self._t0
        for item in self._up.pop_due(self._now):
            if isinstance(item, Setpoint):
                self._logic.position_target(item.mask, modes.MAV_FRAME_LOCAL_NED, _NAN3,
                                            item.vel, item.acc, item.yaw_rad, t,
                                            item.yaw_rate_rad_s)
            else:
                self._downlink(Ack(item.command, cmd.flight_command(
                    self._logic, item.command, item.params, t)))

    def _deliver_down(self) -> None:
        for item in self._down.pop_due(self._now):
            self._counts["received"] += 1
            if isinstance(item, Ack):
                self._commands.on_ack(item, self._now)
            else:
                self._heard.hear(item.name, item.snap, self._now, self._t0)

    # ------------------------------------------------------------------ telemetry
    def telemetry(self) -> Telemetry | None:
        r = self._rules
        return self._heard.telemetry(self._now, r.dialect, r.vehicle, _MAV_TYPE[r.vehicle],
                                     self.settings.target_sysid, self.settings.target_compid)

    def wait_autopilot(self, timeout_s: float) -> bool:
        """Advance the clock until a heartbeat and a position are heard (or timeout_s)."""
        end = self._now + timeout_s
        while self.telemetry() is None and self._now < end:
            self._step_clock()
        return self.telemetry() is not None

    def autopilot_alive(self) -> bool:
        hb = self._heard.hb_s
        return hb is not None and self._now - hb < self.settings.heartbeat_timeout_s

    def truth(self) -> Truth:
        """The simulated vehicle's true state (time since the start of the clock)."""
        return self._logic.truth(self._now - self._t0)

    def failsafe_events(self) -> list[tuple[float, str, str]]:
        return list(self._logic.failsafe_events)

    # ------------------------------------------------------------------ setpoints
    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      yaw: YawTarget | None = None) -> None:
        vel = check_vector("vel_ned_m_s", vel_ned_m_s)
        acc = None if acc_ned_m_s2 is None else check_vector("acc_ned_m_s2", acc_ned_m_s2)
        dv = (self._rules.dialect, self._rules.vehicle)
        use_acc = acc is not None and accel_allowed(*dv)
        if yaw is not None and not modes.yaw_honoured(*dv):
            yaw = None
        angle = None if yaw is None else yaw.yaw_rad
        rate = None if yaw is None else yaw.yaw_rate_rad_s
        sp = Setpoint(modes.velocity_mask(use_acc, angle is not None, rate is not None), vel,
                      acc if use_acc and acc is not None else np.zeros(3),
                      float(angle or 0.0), float(rate or 0.0))
        self._counts["setpoints_sent"] += 1
        self._uplink(sp)

    def stop_setpoints(self) -> None:
        """Nothing to stop: like the pymavlink backend, a setpoint leaves only when sent."""

    def send_heartbeat(self, state_ok: bool) -> None:
        del state_ok  # the autopilot reads no companion heartbeat
        self._counts["sent"] += 1
        self._counts["heartbeats_sent"] += 1

    # ------------------------------------------------------------------ commands
    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        if len(params) > 7 or not all(isinstance(x, int | float) for x in params):
            raise ValueError(f"COMMAND_LONG takes up to 7 numeric params, got {params!r}")
        if self._closed:
            return resolved_future(CommandResult(command, None, 0, 0.0, "link closed"))
        full = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        fut = self._commands.submit(command, full, self._now)
        self._counts["commands_sent"] += 1
        self._uplink(Command(command, full))
        return fut

    def _poll_commands(self) -> None:
        resend, timeouts = self._commands.poll(self._now, self.settings.command_timeout_s,
                                               self.settings.command_retries)
        self._counts["command_timeouts"] += timeouts
        for c in resend:
            self._uplink(c)

    def _dialect_known(self) -> bool:
        return self._heard.hb_s is not None

    def _unknown(self) -> Future[CommandResult]:
        return resolved_future(CommandResult(MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                             "autopilot dialect not known yet"))

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        if not self._dialect_known():
            return self._unknown()
        return self.send_command_async(MAV_CMD_DO_SET_MODE, modes.mode_params(
            self._rules.dialect, self._rules.vehicle, name))

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        return self.send_command_async(MAV_CMD_COMPONENT_ARM_DISARM,
                                       (1.0, ARM_FORCE_MAGIC if force else 0.0))

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        return self.send_command_async(MAV_CMD_COMPONENT_ARM_DISARM,
                                       (0.0, ARM_FORCE_MAGIC if force else 0.0))

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        return self.send_command_async(MAV_CMD_NAV_TAKEOFF, modes.takeoff_params(
            self._rules.dialect, float(alt_m), self._heard.home_alt_m))

    def land_async(self) -> Future[CommandResult]:
        """The LAND mode; a rover holds instead (as the pymavlink backend does)."""
        if self._rules.vehicle == "rover":
            return self.offboard_stop_async()
        return self.set_mode_async("LAND")

    def offboard_start_async(self) -> Future[CommandResult]:
        return self.set_mode_async(self._rules.offboard_mode)

    def offboard_stop_async(self) -> Future[CommandResult]:
        return self.set_mode_async(modes.HOLD_MODE[(self._rules.dialect, self._rules.vehicle)])

    def _run_until_done(self, fut: Future[CommandResult]) -> CommandResult:
        while not fut.done():
            self._step_clock()
        return fut.result()

    def command(self, command: int, params: tuple[float, ...] = ()) -> CommandResult:
        return self._run_until_done(self.send_command_async(command, params))

    # the blocking forms (BlockingCommands') wait on these futures: move the clock for them
    def arm(self, force: bool = False) -> CommandResult:
        return self._run_until_done(self.arm_async(force))

    def disarm(self, force: bool = False) -> CommandResult:
        return self._run_until_done(self.disarm_async(force))

    def set_mode(self, name: str) -> CommandResult:
        return self._run_until_done(self.set_mode_async(name))

    def takeoff(self, alt_m: float) -> CommandResult:
        return self._run_until_done(self.takeoff_async(alt_m))

    def land(self) -> CommandResult:
        return self._run_until_done(self.land_async())

    def offboard_start(self) -> CommandResult:
        return self._run_until_done(self.offboard_start_async())

    def offboard_stop(self) -> CommandResult:
        return self._run_until_done(self.offboard_stop_async())

    # ------------------------------------------------------------------ the rest
    @property
    def stats(self) -> LinkStats:
        c = self._counts
        return LinkStats(sent=c["sent"], received=c["received"],
                         setpoints_sent=c["setpoints_sent"], heartbeats_sent=c["heartbeats_sent"],
                         commands_sent=c["commands_sent"], command_timeouts=c["command_timeouts"])

    def close(self) -> None:
        """Resolve what is pending with "link closed"; later commands resolve at once."""
        self._closed = True
        self._commands.close(self._now)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
