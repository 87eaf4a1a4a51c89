"""Flight logic of the mock autopilot: modes, commands, setpoints, failsafes, dynamics.

No I/O and no threads: every method takes the current time ``now_s`` (seconds, any
monotonic origin), so the rules are testable without a network. :class:`MockAutopilot`
calls it under one lock from its receive and physics threads.

The rules are those of PROTOCOL.md: PX4 refuses OFFBOARD unless setpoints have been
streaming at > 2 Hz for ``offboard_stream_required_s``, falls back per COM_OBL_RC_ACT
after COM_OF_LOSS_T without setpoints, auto-disarms after COM_DISARM_PRFLT without a
takeoff and refuses to disarm in the air (21196 forces); ArduPilot Copter takes off only
on NAV_TAKEOFF in GUIDED, zeroes velocity/acceleration targets after GUID_TIMEOUT and stays
in GUIDED; ArduPilot Rover rejects setpoints with acceleration and turns velocity into
heading and speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from apf_mav.io.mavlink import protocol as modes
from sitl import dynamics as dyn
from sitl.autopilot_config import AutopilotConfig
from sitl.dynamics import MotionCommand, Vec, VehicleState
from sitl.params import ParamStore

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

STREAM_GAP_S = 0.5  # a gap longer than this (i.e. < 2 Hz) restarts the stream
TOOK_OFF_ALT_M = 0.3
TAKEOFF_DONE_M = 0.1  # takeoff complete this close to the altitude (then hold at it)
FORCE_DISARM_MAGIC = 21196

PX4_LOSS_ACTIONS = {0: "POSCTL", 1: "ALTCTL", 2: "STABILIZED", 3: "RTL", 4: "LAND",
                    5: "LOITER"}

# SET_POSITION_TARGET_LOCAL_NED frames each autopilot takes (others are dropped).
_FRAMES = {"px4": (modes.MAV_FRAME_LOCAL_NED, modes.MAV_FRAME_BODY_NED),
           "ardupilot": (modes.MAV_FRAME_LOCAL_NED, modes.MAV_FRAME_LOCAL_OFFSET_NED,
                         modes.MAV_FRAME_BODY_NED, modes.MAV_FRAME_BODY_OFFSET_NED)}

# Mode name -> behaviour.
_BEHAVIOUR = {
    ("px4", "multicopter"): {"OFFBOARD": "offboard", "TAKEOFF": "takeoff", "LAND": "land",
                             "RTL": "rtl"},
    ("px4", "rover"): {"OFFBOARD": "offboard", "RTL": "rtl", "LOITER": "hold"},
    ("ardupilot", "multicopter"): {"GUIDED": "offboard", "LAND": "land", "RTL": "rtl"},
    ("ardupilot", "rover"): {"GUIDED": "offboard", "RTL": "rtl", "SMART_RTL": "rtl",
                             "LOITER": "hold"},
}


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


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A SET_POSITION_TARGET_LOCAL_NED in local NED; NaN marks an ignored component."""

    pos_ned_m: Vec
    vel_ned_m_s: Vec
    acc_ned_m_s2: Vec
    yaw_rad: float | None
    received_s: float
    hold_pos_ned_m: Vec  # where the vehicle was: axes with nothing given hold this
    expires: bool = True  # False for the stop target GUID_TIMEOUT installs

    @property
    def has_vel_or_acc(self) -> bool:
        return bool(np.any(np.isfinite(self.vel_ned_m_s))
                    or np.any(np.isfinite(self.acc_ned_m_s2)))


@dataclass
class _Takeoff:
    alt_m: float  # above home, positive up


@dataclass
class FlightLogic:
    """State machine plus dynamics of one vehicle (not thread-safe: caller locks)."""

    config: AutopilotConfig
    params: ParamStore
    state: VehicleState
    seed: int = 0
    armed: bool = False
    mode: str = ""
    armed_at_s: float = 0.0
    took_off: bool = False
    landed_since_s: float | None = 0.0
    setpoint: Setpoint | None = None
    last_setpoint_s: float | None = None
    stream_start_s: float | None = None
    hold_target: Vec | None = None
    takeoff: _Takeoff | None = None
    failsafe_events: list[tuple[float, str, str]] = field(default_factory=list)
    statustexts: list[tuple[int, str]] = field(default_factory=list)
    setpoints_rejected: int = 0
    setpoints_accepted: int = 0
    setpoints_with_nan: int = 0  # NaN in a field the type_mask said was used
    last_reject_reason: str | None = None
    gust: dyn.GustProcess | None = None

    def __post_init__(self) -> None:
        c = self.config
        self.dialect, self.vehicle = c.dialect, c.vehicle
        self.table = modes.mode_table(c.dialect, c.vehicle)
        if not self.mode:
            self.mode = self._initial_mode()
        if not self.is_copter:
            self.state = dyn.with_position(self.state, [*self.state.pos_ned_m[:2], 0.0])
        elif not self.state.on_ground:  # started in the air: armed, holding there
            self.mode = "LOITER"
            self.armed, self.took_off, self.landed_since_s = True, True, None
            self.hold_target = self.state.pos_ned_m.copy()
        w = c.dynamics.wind
        if w.enabled and c.vehicle == "multicopter":
            self.gust = dyn.GustProcess(w.gust_std_m_s, w.gust_time_constant_s, self.seed)

    def _initial_mode(self) -> str:
        if self.dialect == "px4":
            return "POSCTL" if self.vehicle == "multicopter" else "MANUAL"
        return "STABILIZE" if self.vehicle == "multicopter" else "HOLD"

    # ------------------------------------------------------------------ queries
    @property
    def custom_mode(self) -> int:
        return self.table[self.mode]

    @property
    def behaviour(self) -> str:
        return _BEHAVIOUR[(self.dialect, self.vehicle)].get(self.mode, "hold")

    @property
    def is_copter(self) -> bool:
        return self.vehicle == "multicopter"

    def landed(self) -> bool:
        return self.state.on_ground

    def landed_state(self) -> int:
        if not self.is_copter or (self.state.on_ground
                                  and (self.takeoff is None or not self.armed)):
            return LANDED_ON_GROUND
        if self.takeoff is not None:
            return LANDED_TAKEOFF
        if self.behaviour == "land":
            return LANDED_LANDING
        return LANDED_IN_AIR

    def truth(self, now_s: float) -> Truth:
        s = self.state
        return Truth(now_s, s.pos_ned_m.copy(), s.vel_ned_m_s.copy(), s.acc_ned_m_s2.copy(),
                     s.yaw_rad, self.armed, self.mode, self.landed())

    def offboard_stream_ok(self, now_s: float) -> bool:
        """PX4: have setpoints been streaming (> 2 Hz) long enough to enter OFFBOARD?"""
        if self.last_setpoint_s is None or self.stream_start_s is None:
            return False
        return (now_s - self.last_setpoint_s <= STREAM_GAP_S
                and now_s - self.stream_start_s >= self.config.offboard_stream_required_s)

    def _say(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text[:50]))

    # ------------------------------------------------------------------ commands
    def arm(self, arm: bool, force: bool, now_s: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM; returns a MAV_RESULT."""
        refusal = DENIED if self.dialect == "px4" else FAILED
        if arm:
            if self.armed:
                return ACCEPTED
            if self.dialect == "ardupilot" and self.behaviour in ("land", "rtl"):
                self._say(SEV_CRITICAL, f"Arm: Mode not armable: {self.mode}")
                return FAILED
            self.armed, self.armed_at_s, self.took_off = True, now_s, False
            self.landed_since_s = now_s
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self.is_copter and not self.landed() and not force:
            self._say(SEV_CRITICAL, "Disarming denied: not landed")
            return refusal
        self._disarm("commanded")
        return ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.takeoff = None
        self._say(SEV_INFO, f"Disarmed by {why}")

    def set_mode(self, name: str, now_s: float) -> int:
        """Switch to mode ``name`` (a key of the dialect's table); returns a MAV_RESULT."""
        if name not in self.table:
            return DENIED if self.dialect == "px4" else FAILED
        if name == "OFFBOARD" and self.dialect == "px4" and self.mode != "OFFBOARD" \
                and not self.offboard_stream_ok(now_s):
            self._say(SEV_CRITICAL, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        self._enter_mode(name, now_s)
        return ACCEPTED

    def _enter_mode(self, name: str, now_s: float) -> None:
        if name == self.mode:
            return
        self.mode = name
        self.takeoff = None
        if self.dialect == "ardupilot":
            self.setpoint = None  # GUIDED starts from a position hold where it is
        self.hold_target = self._stop_point()
        if self.dialect == "px4" and name == "TAKEOFF":
            self.takeoff = _Takeoff(self.params.get("MIS_TAKEOFF_ALT"))

    def _stop_point(self) -> Vec:
        p = self.state.pos_ned_m.copy()
        if not self.is_copter or self.state.on_ground:
            p[2] = 0.0
        return p

    def nav_takeoff(self, param7: float, now_s: float) -> int:
        """MAV_CMD_NAV_TAKEOFF. PX4: param7 = altitude AMSL (NaN: MIS_TAKEOFF_ALT);
        ArduPilot: param7 = altitude above home, GUIDED and armed required."""
        if not self.is_copter:
            return UNSUPPORTED
        if self.dialect == "px4":
            if not self.armed:
                return DENIED
            alt = self.params.get("MIS_TAKEOFF_ALT") if not math.isfinite(param7) \
                else param7 - self.config.home.alt_m
            self._enter_mode("TAKEOFF", now_s)
            self.takeoff = _Takeoff(max(alt, 1.0))
            return ACCEPTED
        if self.mode != "GUIDED" or not self.armed or not self.landed() \
                or not math.isfinite(param7) or param7 <= 0.0:
            self._say(SEV_WARNING, "Takeoff refused: need GUIDED, armed, landed, alt > 0")
            return FAILED
        self.takeoff = _Takeoff(param7)
        self.setpoint = None
        return ACCEPTED

    def nav_land(self, now_s: float) -> int:
        if not self.is_copter:
            return UNSUPPORTED
        self._enter_mode("LAND", now_s)
        return ACCEPTED

    def nav_rtl(self, now_s: float) -> int:
        self._enter_mode("RTL", now_s)
        return ACCEPTED

    # ------------------------------------------------------------------ setpoints
    def position_target(self, type_mask: int, frame: int, pos: Vec, vel: Vec, acc: Vec,
                        yaw: float, now_s: float) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED; returns None if taken, else why it was not.

        A NaN in a used field is taken as "not given" (as PX4 does) and counted in
        ``setpoints_with_nan``."""
        why = self._take_target(type_mask, frame, pos, vel, acc, yaw, now_s)
        if why is None:
            self.setpoints_accepted += 1
        else:
            self.setpoints_rejected += 1
            self.last_reject_reason = why
        return why

    def _take_target(self, type_mask: int, frame: int, pos: Vec, vel: Vec, acc: Vec,
                     yaw: float, now_s: float) -> str | None:
        why = self._check_target(type_mask, frame)
        if why is not None:
            return why
        tm = modes.TypeMask
        mask = type_mask
        if self.dialect == "ardupilot" and self.is_copter:
            mask = _coarse_mask(mask)
        p = _masked(pos, mask, (tm.IGNORE_PX, tm.IGNORE_PY, tm.IGNORE_PZ))
        v = _masked(vel, mask, (tm.IGNORE_VX, tm.IGNORE_VY, tm.IGNORE_VZ))
        a = _masked(acc, mask, (tm.IGNORE_AX, tm.IGNORE_AY, tm.IGNORE_AZ))
        if sum(int(np.isnan(x).sum()) for x in (p, v, a)) > sum(
                bin(mask & bits).count("1") for bits in (modes.POSITION_IGNORE_BITS,
                                                         modes.VELOCITY_IGNORE_BITS,
                                                         modes.ACCEL_IGNORE_BITS)):
            self.setpoints_with_nan += 1
        if not self.is_copter:
            p[2], v[2], a[:] = math.nan, math.nan, math.nan
        if not all(np.all(np.isfinite(x) | np.isnan(x)) for x in (p, v, a)):
            return "infinite value in a used field"
        if frame in (modes.MAV_FRAME_BODY_NED, modes.MAV_FRAME_BODY_OFFSET_NED):
            p, v, a = self._body_to_ned(p, v, a)
        elif frame == modes.MAV_FRAME_LOCAL_OFFSET_NED:
            p = self.state.pos_ned_m + p
        yaw_sp = None if mask & tm.IGNORE_YAW or not math.isfinite(yaw) else float(yaw)
        sp = Setpoint(p, v, a, yaw_sp, now_s, self.state.pos_ned_m.copy())
        if not (np.any(np.isfinite(p)) or sp.has_vel_or_acc):
            return "nothing to follow: every field ignored"
        self._note_stream(now_s)
        if self.dialect == "ardupilot" and self.mode != "GUIDED":
            return None  # ArduPilot listens to targets only in GUIDED
        self.setpoint = sp
        return None

    def _check_target(self, type_mask: int, frame: int) -> str | None:
        tm = modes.TypeMask
        frames = _FRAMES[self.dialect]
        if frame not in frames:
            return f"frame {frame} not supported (use one of {sorted(frames)})"
        accel_used = (type_mask & modes.ACCEL_IGNORE_BITS) != modes.ACCEL_IGNORE_BITS
        if type_mask & tm.FORCE and accel_used:
            return "FORCE with acceleration is not supported"
        if self.dialect == "ardupilot" and not self.is_copter and accel_used:
            self._say(SEV_WARNING, "Guided: accel target not supported, ignored")
            return "rover: acceleration targets not supported"
        return None

    def _body_to_ned(self, p: Vec, v: Vec, a: Vec) -> tuple[Vec, Vec, Vec]:
        c, s = math.cos(self.state.yaw_rad), math.sin(self.state.yaw_rad)

        def rot(x: Vec) -> Vec:
            return np.array([c * x[0] - s * x[1], s * x[0] + c * x[1], x[2]])

        return self.state.pos_ned_m + rot(p), rot(v), rot(a)

    def _note_stream(self, now_s: float) -> None:
        if self.last_setpoint_s is None or now_s - self.last_setpoint_s > STREAM_GAP_S:
            self.stream_start_s = now_s
        self.last_setpoint_s = now_s

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float, now_s: float) -> None:
        """Apply the time-driven rules at ``now_s``, then advance the dynamics by ``dt``."""
        self._failsafes(now_s)
        cmd = self._command(now_s)
        lim = self.params.limits()
        tau = self.config.dynamics.velocity_time_constant_s
        if self.is_copter:
            gust = self.gust.step(dt) if self.gust is not None and self.armed \
                and not self.state.on_ground else None
            self.state = dyn.step_multicopter(self.state, cmd, dt, tau, lim, self.armed, gust)
        elif self.config.dynamics.rover_model == "holonomic":
            self.state = dyn.step_rover_holonomic(self.state, cmd, dt, tau, lim, self.armed)
        else:
            self.state = dyn.step_rover_heading_speed(self.state, cmd, dt, tau, lim, self.armed)
        self._after_step(now_s)

    def _failsafes(self, now_s: float) -> None:
        if self.mode == "OFFBOARD" and self.dialect == "px4":
            age = math.inf if self.last_setpoint_s is None else now_s - self.last_setpoint_s
            if age > self.params.get("COM_OF_LOSS_T"):
                self._offboard_lost(now_s)
        if self.dialect == "ardupilot" and self.mode == "GUIDED" and self.setpoint \
                and self.setpoint.has_vel_or_acc and self.setpoint.expires \
                and now_s - self.setpoint.received_s > self.params.get("GUID_TIMEOUT"):
            timeout = self.params.get("GUID_TIMEOUT")
            self.setpoint = Setpoint(np.full(3, math.nan), np.zeros(3), np.full(3, math.nan),
                                     None, now_s, self.state.pos_ned_m.copy(), expires=False)
            self.failsafe_events.append((now_s, "guided_timeout", self.mode))
            if not self.is_copter:
                self._say(SEV_WARNING, f"target not received last {timeout:g}secs, stopping")

    def _offboard_lost(self, now_s: float) -> None:
        action = int(self.params.get("COM_OBL_RC_ACT"))
        self._say(SEV_WARNING, "Failsafe: offboard control lost")
        if action in (6, 7):
            self._enter_mode("LOITER" if self.is_copter else "MANUAL", now_s)
            self._disarm("offboard loss failsafe")
        else:
            target = PX4_LOSS_ACTIONS[action]
            if not self.is_copter and target in ("ALTCTL", "STABILIZED", "LAND"):
                target = "LOITER" if target == "LAND" else "POSCTL"
            self._enter_mode(target, now_s)
        self.failsafe_events.append((now_s, "offboard_loss", self.mode))

    def _after_step(self, now_s: float) -> None:
        z = self.state.pos_ned_m[2]
        if self.armed and z < -TOOK_OFF_ALT_M:
            self.took_off = True
        if self.takeoff is not None and -z >= self.takeoff.alt_m - TAKEOFF_DONE_M:
            self._takeoff_done(now_s)
        on_ground = self.state.on_ground
        if not on_ground:
            self.landed_since_s = None
        elif self.landed_since_s is None:
            self.landed_since_s = now_s
        if self.armed and self.is_copter and on_ground and self.takeoff is None:
            self._auto_disarm(now_s)

    def _takeoff_done(self, now_s: float) -> None:
        alt_m = self.takeoff.alt_m if self.takeoff is not None else -self.state.pos_ned_m[2]
        self.takeoff = None
        if self.dialect == "px4":
            self._enter_mode("LOITER", now_s)
            assert self.hold_target is not None
            self.hold_target[2] = -alt_m
        elif self.setpoint is None:  # no target arrived during the climb: hold there
            p = self.state.pos_ned_m.copy()
            p[2] = -alt_m
            self.setpoint = Setpoint(p, np.full(3, math.nan), np.full(3, math.nan), None,
                                     now_s, p)
        self._say(SEV_INFO, "Takeoff complete")

    def _auto_disarm(self, now_s: float) -> None:
        landed_for = now_s - (self.landed_since_s if self.landed_since_s is not None else now_s)
        if self.dialect == "px4":
            if not self.took_off:
                limit = self.params.get("COM_DISARM_PRFLT")
                if limit > 0 and now_s - self.armed_at_s > limit:
                    self._disarm("auto preflight disarming")
            else:
                limit = self.params.get("COM_DISARM_LAND")
                if limit > 0 and landed_for > limit:
                    self._disarm("landing")
            return
        limit = self.params.get("DISARM_DELAY")
        if self.behaviour in ("land", "rtl") and self.took_off and landed_for > 1.0:
            self._disarm("land complete")
        elif limit > 0 and landed_for > limit:
            self._disarm("auto disarm")

    # ------------------------------------------------------------------ guidance
    def _command(self, now_s: float) -> MotionCommand:
        if not self.armed:
            return MotionCommand.stop()
        lim = self.params.limits()
        k = self.config.dynamics.position_gain_1_s
        p = self.state.pos_ned_m
        if self.takeoff is not None:
            target = np.array([self._hold()[0], self._hold()[1], -self.takeoff.alt_m])
            v = dyn.position_hold_velocity(target, p, k, lim)
            to_go = max(self.takeoff.alt_m + p[2], 0.0)
            brake = 0.5 * lim.max_accel_down_m_s2  # stops the climb at the altitude
            v[2] = -min(lim.takeoff_speed_m_s, dyn.sqrt_controller_speed(to_go, k, brake))
            return MotionCommand(v, np.zeros(3))
        b = self.behaviour
        if b == "offboard":
            return self._follow_setpoint(lim, k)
        if b == "land":
            v = dyn.position_hold_velocity(self._hold(), p, k, lim)
            v[2] = lim.land_speed_m_s
            return MotionCommand(v, np.zeros(3))
        if b == "rtl":
            return self._rtl(lim, k)
        if b == "hold" or self.is_copter:
            return MotionCommand(dyn.position_hold_velocity(self._hold(), p, k, lim),
                                 np.zeros(3))
        return MotionCommand.stop()

    def _hold(self) -> Vec:
        if self.hold_target is None:
            self.hold_target = self._stop_point()
        return self.hold_target

    def _follow_setpoint(self, lim: dyn.VehicleLimits, k: float) -> MotionCommand:
        sp = self.setpoint
        p, v_now = self.state.pos_ned_m, self.state.vel_ned_m_s
        if self.dialect == "ardupilot" and self.is_copter and self.state.on_ground:
            return MotionCommand.stop()  # ArduCopter needs NAV_TAKEOFF to leave the ground
        if sp is None:
            return MotionCommand(dyn.position_hold_velocity(self._hold(), p, k, lim),
                                 np.zeros(3))
        has_pos = np.isfinite(sp.pos_ned_m)
        has_vel = np.isfinite(sp.vel_ned_m_s)
        has_acc = np.isfinite(sp.acc_ned_m_s2)
        hold = ~has_pos & ~has_vel & ~has_acc  # nothing given on this axis: hold it
        target = np.where(has_pos, sp.pos_ned_m, np.where(hold, sp.hold_pos_ned_m, p))
        v_pos = dyn.position_hold_velocity(target, p, k, lim)
        ff = np.where(has_vel, sp.vel_ned_m_s, 0.0)
        vel = np.where(has_pos | hold, v_pos + ff, np.where(has_vel, sp.vel_ned_m_s, v_now))
        acc = np.where(has_acc, sp.acc_ned_m_s2, 0.0)
        return MotionCommand(dyn.limit_velocity(vel, lim), acc, sp.yaw_rad)

    def _rtl(self, lim: dyn.VehicleLimits, k: float) -> MotionCommand:
        p = self.state.pos_ned_m
        home_dist = float(np.hypot(p[0], p[1]))
        if not self.is_copter:
            if home_dist < 0.5:
                return MotionCommand.stop()
            return MotionCommand(dyn.position_hold_velocity(np.zeros(3), p, k, lim),
                                 np.zeros(3))
        if home_dist < 0.5:
            v = dyn.position_hold_velocity(np.array([0.0, 0.0, p[2]]), p, k, lim)
            v[2] = lim.land_speed_m_s
            return MotionCommand(v, np.zeros(3))
        alt = max(lim.rtl_alt_m, -p[2])
        if -p[2] < lim.rtl_alt_m - 0.5:  # climb first
            target = np.array([p[0], p[1], -alt])
        else:
            target = np.array([0.0, 0.0, -alt])
        return MotionCommand(dyn.position_hold_velocity(target, p, k, lim), np.zeros(3))


def _masked(values: Vec, mask: int, bits: tuple[int, int, int]) -> Vec:
    out = np.array(values, dtype=np.float64)
    for i, bit in enumerate(bits):
        if mask & bit:
            out[i] = math.nan
    return out


def _coarse_mask(mask: int) -> int:
    """ArduCopter: any ignore bit of a vector ignores the whole vector."""
    for group in (modes.POSITION_IGNORE_BITS, modes.VELOCITY_IGNORE_BITS,
                  modes.ACCEL_IGNORE_BITS):
        if mask & group:
            mask |= group
    return mask
