"""A test double of the vehicle link: the mock autopilot's own flight rules, no sockets.

:class:`FlightLink` implements the companion's vehicle-link Protocol over
:class:`sitl.flight.FlightLogic` (the rules and dynamics :class:`sitl.autopilot.MockAutopilot`
runs), driven by a clock the test injects (any ``() -> float`` of monotonic seconds): every
call first steps the physics on its own grid up to the clock's time, so with a manual
clock the whole flight is deterministic and as fast as the CPU allows. Commands are
answered at once (already-resolved futures). It stands in until ``sitl/simlink.py``'s
``SimulatedVehicleLink`` is on main.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import replace
from typing import Any

import numpy as np

from apf_mav.io.mavlink import CommandResult, LinkSettings, LinkStats, Telemetry
from apf_mav.io.mavlink import protocol as modes
from sitl.autopilot_config import AutopilotConfig
from sitl.dynamics import VehicleState
from sitl.flight import LANDED_ON_GROUND, FlightLogic
from sitl.params import ParamStore

MAV_CMD_ARM, MAV_CMD_SET_MODE, MAV_CMD_TAKEOFF, MAV_CMD_LAND = 400, 176, 22, 21


def _done(command: int, result: int) -> Future[CommandResult]:
    fut: Future[CommandResult] = Future()
    fut.set_result(CommandResult(command, result, 1, 0.0))
    return fut


class FlightLink:
    """A simulated vehicle behind the link Protocol (see the module docstring).

    ``position_rate_hz``: how often a new LOCAL_POSITION_NED "arrives" (the telemetry's
    ``time_s`` advances on that grid); ``physics_hz``: the dynamics step (default the
    autopilot config's ``rate_hz``, as the mock). Set ``position_stream = False`` to stop
    the position stream (the telemetry ages), or
    ``heartbeat = False`` to stop the autopilot's heartbeat.
    """

    def __init__(self, clock: Callable[[], float], *, dialect: str = "px4",
                 vehicle: str = "multicopter", start_ned_m: object = (0.0, 0.0, 0.0),
                 physics_hz: float | None = None, position_rate_hz: float = 30.0,
                 config: AutopilotConfig | None = None) -> None:
        self.config = config or AutopilotConfig(dialect=dialect, vehicle=vehicle)  # type: ignore[arg-type]
        self.settings = LinkSettings.model_validate({})
        self.params = ParamStore(self.config.dialect, self.config.vehicle, self.config.params)
        self.logic = FlightLogic(self.config, self.params, VehicleState.at_rest(start_ned_m))
        self._clock = clock
        self._dt = 1.0 / (physics_hz or self.config.rate_hz)
        self._pos_dt = 1.0 / position_rate_hz
        self._t0 = clock()
        self._steps = 0
        self._pos_time_s = self._t0
        self._pos: tuple[np.ndarray, np.ndarray] = (self.logic.state.pos_ned_m.copy(),
                                                    self.logic.state.vel_ned_m_s.copy())
        self.position_stream = True
        self.heartbeat = True
        self._hb_time_s = self._t0
        self.sent: list[tuple[float, np.ndarray, np.ndarray | None]] = []
        self.commands: list[tuple[float, str, Any]] = []
        self.heartbeats_sent = 0
        self.stop_calls = 0
        self.closed = False

    # ------------------------------------------------------------------ time
    def _now(self) -> float:
        """Step the physics up to the clock; the autopilot's own time (s since start)."""
        target = self._clock() - self._t0
        while (self._steps + 1) * self._dt <= target + 1e-12:
            self._steps += 1
            t = self._steps * self._dt
            self.logic.step(self._dt, t)
            mono = self._t0 + t
            if self.position_stream and mono - self._pos_time_s >= self._pos_dt - 1e-9:
                self._pos_time_s = mono
                self._pos = (self.logic.state.pos_ned_m.copy(),
                             self.logic.state.vel_ned_m_s.copy())
            if self.heartbeat:
                self._hb_time_s = mono
        return target

    def advance(self, dt_s: float) -> None:
        """Step the physics up to the clock (which the caller moved by ``dt_s``)."""
        self._now()

    def truth(self) -> Any:
        return self.logic.truth(self._now())

    # ------------------------------------------------------------------ telemetry
    def telemetry(self) -> Telemetry | None:
        self._now()
        now = self._clock()
        lg = self.logic
        mav_type = 2 if lg.vehicle == "multicopter" else 10
        return Telemetry(
            time_s=self._pos_time_s, pos_ned_m=self._pos[0].copy(),
            vel_ned_m_s=self._pos[1].copy(), armed=lg.armed, mode=lg.mode,
            custom_mode=lg.custom_mode, landed=lg.landed_state() == LANDED_ON_GROUND,
            dialect=lg.dialect, vehicle=lg.vehicle, mav_type=mav_type,  # type: ignore[arg-type]
            sysid=1, compid=1, heartbeat_age_s=now - self._hb_time_s,
            position_age_s=now - self._pos_time_s,
            home_alt_amsl_m=self.config.home.alt_m)

    def wait_autopilot(self, timeout_s: float) -> bool:
        return True

    def autopilot_alive(self) -> bool:
        self._now()
        return self._clock() - self._hb_time_s < self.settings.heartbeat_timeout_s

    # ------------------------------------------------------------------ setpoints
    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      yaw: object = None) -> None:
        del yaw  # this double flies no heading
        vel = np.asarray(vel_ned_m_s, float)
        if vel.shape != (3,) or not np.all(np.isfinite(vel)):
            raise ValueError(f"vel_ned_m_s must be 3 finite numbers, got {vel}")
        t = self._now()
        self.sent.append((self._clock(), vel.copy(), None if acc_ned_m_s2 is None
                          else np.asarray(acc_ned_m_s2, float).copy()))
        if acc_ned_m_s2 is not None:
            mask, acc = modes.MASK_VELOCITY_ACCEL, np.asarray(acc_ned_m_s2, float)
        else:
            mask, acc = modes.MASK_VELOCITY, np.zeros(3)
        self.logic.position_target(mask, modes.MAV_FRAME_LOCAL_NED, np.zeros(3), vel, acc,
                                   0.0, t)

    def stop_setpoints(self) -> None:
        self.stop_calls += 1

    def send_heartbeat(self, state_ok: bool) -> None:
        self.heartbeats_sent += 1

    # ------------------------------------------------------------------ commands
    def _log(self, kind: str, arg: Any = None) -> None:
        self.commands.append((self._clock(), kind, arg))

    def send_command_async(self, command: int, params: tuple[float, ...] = ()
                           ) -> Future[CommandResult]:
        return _done(command, 3)  # UNSUPPORTED

    def command(self, command: int, params: tuple[float, ...] = ()) -> CommandResult:
        return self.send_command_async(command, params).result()

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        self._log("arm")
        return _done(MAV_CMD_ARM, self.logic.arm(True, force, self._now()))

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        self._log("disarm")
        return _done(MAV_CMD_ARM, self.logic.arm(False, force, self._now()))

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        self._log("set_mode", name)
        return _done(MAV_CMD_SET_MODE, self.logic.set_mode(name, self._now()))

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        self._log("takeoff", alt_m)
        param7 = alt_m + self.config.home.alt_m if self.logic.dialect == "px4" else alt_m
        return _done(MAV_CMD_TAKEOFF, self.logic.nav_takeoff(param7, self._now()))

    def land_async(self) -> Future[CommandResult]:
        self._log("land")
        return _done(MAV_CMD_LAND, self.logic.nav_land(self._now()))

    def offboard_start_async(self) -> Future[CommandResult]:
        return self.set_mode_async(modes.OFFBOARD_MODE[self.logic.dialect])

    def offboard_stop_async(self) -> Future[CommandResult]:
        return self.set_mode_async(modes.HOLD_MODE[(self.logic.dialect, self.logic.vehicle)])

    def arm(self, force: bool = False) -> CommandResult:
        return self.arm_async(force).result()

    def disarm(self, force: bool = False) -> CommandResult:
        return self.disarm_async(force).result()

    def set_mode(self, name: str) -> CommandResult:
        return self.set_mode_async(name).result()

    def takeoff(self, alt_m: float) -> CommandResult:
        return self.takeoff_async(alt_m).result()

    def land(self) -> CommandResult:
        return self.land_async().result()

    def offboard_start(self) -> CommandResult:
        return self.offboard_start_async().result()

    def offboard_stop(self) -> CommandResult:
        return self.offboard_stop_async().result()

    # ------------------------------------------------------------------ the rest
    @property
    def stats(self) -> LinkStats:
        return LinkStats(setpoints_sent=len(self.sent), heartbeats_sent=self.heartbeats_sent,
                         commands_sent=len(self.commands))

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> FlightLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def corrupted(tel: Telemetry | None) -> Telemetry | None:
    """``tel`` with a NaN down position (what a broken LOCAL_POSITION_NED would give)."""
    if tel is None:
        return None
    pos = tel.pos_ned_m.copy()
    pos[2] = math.nan
    return replace(tel, pos_ned_m=pos)
