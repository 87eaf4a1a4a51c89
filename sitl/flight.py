"""Flight logic of the mock autopilot: modes, commands, setpoints, failsafes, dynamics.

No I/O and no threads: every method takes the current time ``now_s`` (seconds, any
monotonic origin), so the rules are testable without a network and the same object runs
behind the UDP mock (:class:`sitl.autopilot.MockAutopilot`, under its lock) and the
simulated link (:class:`sitl.simlink.SimulatedVehicleLink`, on an injected clock).

What every autopilot shares lives here: arming bookkeeping, takeoff progress, landed
detection, setpoint intake and the guidance per :class:`~sitl.rules.Behaviour`. What PX4
and ArduPilot do differently is asked of the :class:`~sitl.rules.AutopilotRules` object
(``self.rules``): ``sitl/rules_px4.py``, ``sitl/rules_ardupilot.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from apf_mav.io.mavlink import protocol as modes
from sitl import dynamics as dyn
from sitl import guidance
from sitl.autopilot_config import AutopilotConfig
from sitl.dynamics import MotionCommand, Vec, VehicleState
from sitl.geo import MockGeo
from sitl.params import ParamStore
from sitl.rules import (
    ACCEPTED,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    SEV_CRITICAL,
    SEV_INFO,
    UNSUPPORTED,
    AutopilotRules,
    Behaviour,
)
from sitl.rules_ardupilot import ArduPilotRules
from sitl.rules_px4 import Px4Rules
from sitl.setpoints import Setpoint, accel_used, check_frame_and_force, parse_target
from sitl.vehicle_loops import FirstOrderLoop, VelocityLoop

__all__ = ["FlightLogic", "Setpoint", "Truth"]

TOOK_OFF_ALT_M = 0.3
TAKEOFF_DONE_M = 0.1  # takeoff complete this close to the altitude (then hold at it)
FORCE_DISARM_MAGIC = 21196


@dataclass(frozen=True, slots=True)
class Truth:
    """The vehicle's true state at ``time_s`` (seconds since the autopilot started)."""

    time_s: float
    pos_ned_m: Vec
    vel_ned_m_s: Vec
    acc_ned_m_s2: Vec
    yaw_rad: float
    armed: bool
    mode: str
    landed: bool



def rules_for(dialect: str, vehicle: str, params: ParamStore) -> AutopilotRules:
    """The rules of ``dialect`` (px4 | ardupilot) for ``vehicle`` (multicopter | rover).

    Raises
    ------
    ValueError
        An unknown dialect.
    """
    if dialect == "px4":
        return Px4Rules(vehicle, params)
    if dialect == "ardupilot":
        return ArduPilotRules(vehicle, params)
    raise ValueError(f"unknown dialect {dialect!r}: expected 'px4' or 'ardupilot'")


class FlightLogic:
    """State machine plus dynamics of one vehicle (not thread-safe: the caller locks).

    Parameters
    ----------
    config, params
        The autopilot's configuration and its live parameters.
    state
        The start: a multicopter above the ground starts armed, holding there; a rover
        is put on the ground.
    seed
        Seeds the wind gusts.
    """

    def __init__(self, config: AutopilotConfig, params: ParamStore, state: VehicleState,
                 seed: int = 0) -> None:
        self.config = config
        self.params = params
        self.rules: AutopilotRules = rules_for(config.dialect, config.vehicle, params)
        self.dialect, self.vehicle = config.dialect, config.vehicle
        self.is_copter = self.rules.is_copter
        self.table = self.rules.table
        self.state = state
        self.geo = MockGeo(config.home)
        self.armed = False
        self.mode = self.rules.initial_mode()
        self.armed_at_s = 0.0
        self.took_off = False
        self.landed_since_s: float | None = 0.0
        self.setpoint: Setpoint | None = None
        self.last_setpoint_s: float | None = None
        self.hold_target: Vec | None = None
        self.takeoff_alt_m: float | None = None  # above home, while a takeoff runs
        self.failsafe_events: list[tuple[float, str, str]] = []
        self.statustexts: list[tuple[int, str]] = []
        self.setpoints_rejected = 0
        self.setpoints_accepted = 0
        self.setpoints_with_nan = 0  # NaN in a field the type_mask said was used
        self.last_reject_reason: str | None = None
        d = config.dynamics
        self.loop: VelocityLoop = (self.rules.velocity_loop()
                                   if self.is_copter and d.model == "autopilot"
                                   else FirstOrderLoop(d.velocity_time_constant_s))
        self.gust = (dyn.GustProcess(d.wind.gust_std_m_s, d.wind.gust_time_constant_s, seed)
                     if d.wind.enabled and self.is_copter else None)
        if not self.is_copter:
            self.state = dyn.with_position(self.state, [*self.state.pos_ned_m[:2], 0.0])
        elif not self.state.on_ground:  # started in the air: armed, holding there
            self.mode = self.rules.air_start_mode()
            self.armed, self.took_off, self.landed_since_s = True, True, None
            self.hold_target = self.state.pos_ned_m.copy()

    # ------------------------------------------------------------------ queries
    @property
    def custom_mode(self) -> int:
        return self.table[self.mode]

    @property
    def behaviour(self) -> Behaviour:
        return self.rules.behaviour(self.mode)

    def landed(self) -> bool:
        return self.state.on_ground

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if not self.is_copter or (self.state.on_ground
                                  and (self.takeoff_alt_m is None or not self.armed)):
            return LANDED_ON_GROUND
        if self.takeoff_alt_m is not None:
            return LANDED_TAKEOFF
        if self.behaviour is Behaviour.LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    def truth(self, now_s: float) -> Truth:
        s = self.state
        return Truth(now_s, s.pos_ned_m.copy(), s.vel_ned_m_s.copy(), s.acc_ned_m_s2.copy(),
                     s.yaw_rad, self.armed, self.mode, self.landed())

    # ------------------------------------------------------------------ for the rules
    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (50 characters at most)."""
        self.statustexts.append((severity, text[:50]))

    def disarm(self, why: str) -> None:
        self.armed = False
        self.takeoff_alt_m = None
        self.say(SEV_INFO, f"Disarmed by {why}")

    def enter_mode(self, name: str, now_s: float) -> None:
        """Switch to ``name`` unconditionally (the hold point is where the vehicle is)."""
        del now_s
        if name == self.mode:
            return
        self.mode = name
        self.takeoff_alt_m = None
        self.hold_target = self._stop_point()
        self.rules.mode_entered(self, name)

    def start_takeoff(self, alt_m: float) -> None:
        self.takeoff_alt_m = alt_m

    def hold_at_altitude(self, alt_m: float) -> None:
        """Hold where the vehicle is horizontally, at ``alt_m`` above home."""
        self._hold()[2] = -alt_m

    def hold_position_target(self, alt_m: float, now_s: float) -> None:
        """A position target here, at ``alt_m`` above home (ArduCopter after takeoff)."""
        p = self.state.pos_ned_m.copy()
        p[2] = -alt_m
        self.setpoint = Setpoint.hold(p, now_s)

    def stop_in_place(self, now_s: float) -> None:
        """Replace the target by zero velocity (ArduPilot's GUID_TIMEOUT)."""
        self.setpoint = Setpoint.stop(self.state, now_s)

    def _stop_point(self) -> Vec:
        p = self.state.pos_ned_m.copy()
        if not self.is_copter or self.state.on_ground:
            p[2] = 0.0
        return p

    def _hold(self) -> Vec:
        if self.hold_target is None:
            self.hold_target = self._stop_point()
        return self.hold_target

    # ------------------------------------------------------------------ commands
    def arm(self, arm: bool, force: bool, now_s: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM; returns a MAV_RESULT."""
        if arm:
            if self.armed:
                return ACCEPTED
            refused = self.rules.refuse_arm(self)
            if refused is not None:
                return refused
            self.armed, self.armed_at_s, self.took_off = True, now_s, False
            self.landed_since_s = now_s
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self.is_copter and not self.landed() and not force:
            self.say(SEV_CRITICAL, "Disarming denied: not landed")
            return self.rules.refusal
        self.disarm("commanded")
        return ACCEPTED

    def set_mode(self, name: str, now_s: float) -> int:
        """Switch to mode ``name`` (a key of the mode table); returns a MAV_RESULT."""
        if name not in self.table:
            return self.rules.refusal
        refused = self.rules.refuse_mode(self, name, now_s)
        if refused is not None:
            return refused
        self.enter_mode(name, now_s)
        return ACCEPTED

    def nav_takeoff(self, param7: float, now_s: float) -> int:
        """MAV_CMD_NAV_TAKEOFF (multicopters; the rules say what param7 means)."""
        if not self.is_copter:
            return UNSUPPORTED
        return self.rules.nav_takeoff(self, param7, now_s)

    def nav_land(self, now_s: float) -> int:
        if not self.is_copter:
            return UNSUPPORTED
        self.enter_mode("LAND", now_s)
        return ACCEPTED

    def nav_rtl(self, now_s: float) -> int:
        self.enter_mode("RTL", now_s)
        return ACCEPTED

    def set_global_origin(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> bool:
        """SET_GPS_GLOBAL_ORIGIN: move the local origin (an EKF origin reset) where the
        autopilot allows it; False when refused or not a WGS84 point."""
        if not self.rules.origin_reset_allowed or not (abs(lat_deg) <= 90.0
                                                        and abs(lon_deg) <= 180.0
                                                        and abs(alt_amsl_m) < 1e5):
            return False
        self.geo.set_origin(lat_deg, lon_deg, alt_amsl_m)
        return True

    # ------------------------------------------------------------------ setpoints
    def position_target(self, type_mask: int, frame: int, pos: Vec, vel: Vec, acc: Vec,
                        yaw: float, now_s: float, yaw_rate: float = math.nan) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED; returns None if taken, else why it was not."""
        if frame == modes.MAV_FRAME_LOCAL_NED:  # relative to the announced origin
            pos = self.geo.internal(pos)
        why = self._take_target(type_mask, frame, pos, vel, acc, yaw, yaw_rate, now_s)
        if why is None:
            self.setpoints_accepted += 1
        else:
            self.setpoints_rejected += 1
            self.last_reject_reason = why
        return why

    def _take_target(self, type_mask: int, frame: int, pos: Vec, vel: Vec, acc: Vec,
                     yaw: float, yaw_rate: float, now_s: float) -> str | None:
        why = check_frame_and_force(type_mask, frame, self.rules.frames) \
            or self.rules.refuse_target(self, accel_used(type_mask))
        if why is not None:
            return why
        parsed = parse_target(self.rules.target_mask(type_mask), frame, pos, vel, acc, yaw,
                              self.state, not self.is_copter, now_s, yaw_rate)
        self.setpoints_with_nan += int(parsed.nan_in_used_field)
        if parsed.setpoint is None:
            return parsed.reason
        self.last_setpoint_s = now_s
        if self.rules.follows_targets(self.mode):
            self.setpoint = parsed.setpoint
            self.rules.target_taken(self)
        return None

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float, now_s: float) -> None:
        """Apply the time-driven rules at ``now_s``, then advance the dynamics by ``dt``."""
        self.rules.failsafes(self, now_s)
        cmd = self._command()
        lim = self.params.limits()
        if self.is_copter:
            gust = self.gust.step(dt) if self.gust is not None and self.armed \
                and not self.state.on_ground else None
            self.state = dyn.step_multicopter(self.state, cmd, dt, self.loop, lim, self.armed,
                                              gust)
        else:
            tau = self.config.dynamics.velocity_time_constant_s
            step = (dyn.step_rover_holonomic if self.config.dynamics.rover_model == "holonomic"
                    else dyn.step_rover_heading_speed)
            self.state = step(self.state, cmd, dt, tau, lim, self.armed)
        self._after_step(now_s)

    def _after_step(self, now_s: float) -> None:
        z = self.state.pos_ned_m[2]
        if self.armed and z < -TOOK_OFF_ALT_M:
            self.took_off = True
        alt = self.takeoff_alt_m
        if alt is not None and -z >= alt - TAKEOFF_DONE_M:
            self.takeoff_alt_m = None
            self.rules.takeoff_done(self, now_s, alt)
            self.say(SEV_INFO, "Takeoff complete")
        on_ground = self.state.on_ground
        if not on_ground:
            self.landed_since_s = None
        elif self.landed_since_s is None:
            self.landed_since_s = now_s
        if self.armed and self.is_copter and on_ground and self.takeoff_alt_m is None:
            since = self.landed_since_s if self.landed_since_s is not None else now_s
            self.rules.auto_disarm(self, now_s, now_s - since)

    # ------------------------------------------------------------------ guidance
    def _command(self) -> MotionCommand:
        if not self.armed:
            return MotionCommand.stop()
        lim = self.params.limits()
        k = self.config.dynamics.position_gain_1_s
        p = self.state.pos_ned_m
        if self.takeoff_alt_m is not None:
            return guidance.takeoff(self._hold(), self.takeoff_alt_m, p, k, lim)
        b = self.behaviour
        if b is Behaviour.OFFBOARD:
            if self.is_copter and self.state.on_ground \
                    and not self.rules.leaves_ground_on_velocity():
                return MotionCommand.stop()  # ArduCopter needs NAV_TAKEOFF to leave
            if self.setpoint is None:
                return guidance.hold(self._hold(), p, k, lim)
            return guidance.follow(self.setpoint, p, self.state.vel_ned_m_s, k, lim)
        if b is Behaviour.LAND:
            return guidance.land(self._hold(), p, k, lim)
        if b is Behaviour.RTL:
            return guidance.rtl(p, k, lim, self.is_copter)
        if b is Behaviour.IDLE:
            return MotionCommand.stop()
        return guidance.hold(self._hold(), p, k, lim)  # HOLD (and TAKEOFF once done)

