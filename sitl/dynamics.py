"""Vehicle dynamics of the mock autopilot: pure, deterministic, numpy only.

Frames: local NED, metres, seconds; z is down, so the ground is z = 0 and the vehicle is
in the air when z < 0. Arrays are shape (3,) floats (the rover keeps z = 0).

Multicopter: the velocity command (clipped to the speed limits), its acceleration
feed-forward ``a_ff`` and an Ornstein-Uhlenbeck gust ``w_gust`` added to the command (a
disturbance the loop does not reject; mean wind is taken out by the autopilot's
integrator and so is not modelled) go through the autopilot's own velocity loop,
:mod:`sitl.vehicle_loops` (PX4's PID, ArduCopter's jerk-limited shaping, or a first-order
lag).

Rover: holonomic (the same loop in 2-D) or ArduPilot style: the velocity command becomes
a heading atan2(vy, vx) reached at a limited turn rate and a forward speed |v| reached
through the same first-order, acceleration-limited loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sitl.params import VehicleLimits
from sitl.vehicle_loops import GRAVITY_M_S2, VelocityLoop, clip_norm, first_order_step

__all__ = ["GRAVITY_M_S2", "MotionCommand", "VehicleState", "clip_norm", "limit_velocity",
           "step_multicopter", "step_rover_heading_speed", "step_rover_holonomic"]

Vec = NDArray[np.float64]
GROUND_EPS_M = 1e-3


def vec3(values: object) -> Vec:
    """A float64 copy of shape (3,); raises ``ValueError`` on a wrong shape or NaN."""
    arr = np.array(values, dtype=np.float64).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"expected 3 components (north, east, down), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"expected finite values, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, slots=True)
class VehicleState:
    """True vehicle state. ``yaw_rad`` from north, clockwise (NED)."""

    pos_ned_m: Vec
    vel_ned_m_s: Vec
    acc_ned_m_s2: Vec
    yaw_rad: float = 0.0

    @property
    def on_ground(self) -> bool:
        return bool(self.pos_ned_m[2] >= -GROUND_EPS_M)

    @staticmethod
    def at_rest(pos_ned_m: object = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> VehicleState:
        return VehicleState(vec3(pos_ned_m), np.zeros(3), np.zeros(3), yaw_rad)


@dataclass(frozen=True, slots=True)
class MotionCommand:
    """What the flight logic asks the dynamics for.

    ``vel_ned_m_s`` is the velocity reference; ``acc_ff_ned_m_s2`` its feed-forward
    (zeros when not given); ``yaw_rad`` a heading to turn to (None: keep), else
    ``yaw_rate_rad_s`` a turn rate (None: none); both within the turn-rate limit.
    """

    vel_ned_m_s: Vec
    acc_ff_ned_m_s2: Vec
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    @staticmethod
    def stop() -> MotionCommand:
        return MotionCommand(np.zeros(3), np.zeros(3))


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def limit_velocity(vel: Vec, limits: VehicleLimits) -> Vec:
    """Clip a velocity command: horizontal norm, climb (-z) and descent (+z) limits."""
    out = vel.copy()
    n = math.hypot(vel[0], vel[1])
    lim = limits.max_speed_xy_m_s
    if n > lim:
        out[:2] *= lim / n  # (lim = 0: stopped)
    out[2] = min(max(vel[2], -limits.max_speed_up_m_s), limits.max_speed_down_m_s)
    return out


def step_multicopter(state: VehicleState, cmd: MotionCommand, dt: float, loop: VelocityLoop,
                     limits: VehicleLimits, armed: bool,
                     gust_m_s: Vec | None = None) -> VehicleState:
    """Advance a multicopter by ``dt`` seconds through its autopilot's velocity ``loop``.

    Disarmed in the air it falls at g; disarmed or armed-and-not-climbing on the ground it
    stays put (PX4 and ArduPilot block horizontal motion until takeoff) and the loop is
    reset (the controllers start afresh at takeoff).
    """
    p, v = state.pos_ned_m, state.vel_ned_m_s
    if not armed or (state.on_ground and cmd.vel_ned_m_s[2] >= 0.0 and v[2] >= 0.0):
        if state.on_ground:
            loop.reset(np.zeros(3))
            return VehicleState(np.array([p[0], p[1], 0.0]), np.zeros(3), np.zeros(3),
                                state.yaw_rad)
        loop.reset(v)
        a = np.array([0.0, 0.0, GRAVITY_M_S2])
        return _ground_contact(p + v * dt + 0.5 * a * dt * dt, v + a * dt, a, state.yaw_rad)
    v_ref = limit_velocity(cmd.vel_ned_m_s, limits)
    if gust_m_s is not None:
        v_ref = v_ref + gust_m_s
    v_new, disp = loop.step(v, v_ref, cmd.acc_ff_ned_m_s2, dt, limits)
    p_new = p + disp
    return _ground_contact(p_new, v_new, (v_new - v) / dt, _turn(state.yaw_rad, cmd, dt,
                                                                 limits))


def _turn(yaw_rad: float, cmd: MotionCommand, dt: float, limits: VehicleLimits) -> float:
    max_rate = limits.max_turn_rate_rad_s
    if cmd.yaw_rad is not None:
        return turn_toward(yaw_rad, cmd.yaw_rad, max_rate * dt)
    if cmd.yaw_rate_rad_s is not None:
        return wrap_pi(yaw_rad + min(max(cmd.yaw_rate_rad_s, -max_rate), max_rate) * dt)
    return yaw_rad


def turn_toward(yaw_rad: float, target_rad: float, max_step_rad: float) -> float:
    """Heading moved toward ``target_rad`` the short way, by at most ``max_step_rad``."""
    return wrap_pi(yaw_rad + min(max(wrap_pi(target_rad - yaw_rad), -max_step_rad),
                                 max_step_rad))


def _ground_contact(p: Vec, v: Vec, a: Vec, yaw: float) -> VehicleState:
    if p[2] >= 0.0:
        p = np.array([p[0], p[1], 0.0])
        if v[2] > 0.0:
            v = np.array([v[0], v[1], 0.0])
            a = np.array([a[0], a[1], 0.0])
    return VehicleState(p, v, a, yaw)


def step_rover_holonomic(state: VehicleState, cmd: MotionCommand, dt: float, tau: float,
                         limits: VehicleLimits, armed: bool) -> VehicleState:
    """A holonomic ground vehicle: the multicopter's horizontal loop, z pinned to 0."""
    v = state.vel_ned_m_s
    target = np.zeros(2)
    if armed:
        target = clip_norm(cmd.vel_ned_m_s[:2], limits.max_speed_xy_m_s) \
            + tau * cmd.acc_ff_ned_m_s2[:2]
    v_xy, d_xy = first_order_step(v[:2], target, dt, tau, limits.max_accel_xy_m_s2,
                              limits.max_accel_xy_m_s2, norm=True)
    speed = float(np.linalg.norm(v_xy))
    yaw = math.atan2(v_xy[1], v_xy[0]) if speed > 0.1 else state.yaw_rad
    if cmd.yaw_rad is not None and speed <= 0.1:
        yaw = wrap_pi(cmd.yaw_rad)
    p = state.pos_ned_m + np.array([d_xy[0], d_xy[1], 0.0])
    p[2] = 0.0
    v_new = np.array([v_xy[0], v_xy[1], 0.0])
    return VehicleState(p, v_new, (v_new - v) / dt, yaw)


def step_rover_heading_speed(state: VehicleState, cmd: MotionCommand, dt: float, tau: float,
                             limits: VehicleLimits, armed: bool) -> VehicleState:
    """ArduPilot-style rover: heading atan2(vy, vx) at a limited turn rate, speed |v|.

    The forward speed never goes negative (no reversing). Acceleration feed-forward is
    ignored (ArduPilot Rover rejects acceleration targets).
    """
    v = state.vel_ned_m_s
    heading = np.array([math.cos(state.yaw_rad), math.sin(state.yaw_rad)])
    speed = max(float(v[:2] @ heading), 0.0)
    speed_cmd = min(float(np.linalg.norm(cmd.vel_ned_m_s[:2])), limits.max_speed_xy_m_s)
    yaw = state.yaw_rad
    max_turn = limits.max_turn_rate_rad_s * dt
    if armed and speed_cmd > 1e-3:
        yaw = turn_toward(yaw, math.atan2(cmd.vel_ned_m_s[1], cmd.vel_ned_m_s[0]), max_turn)
    elif armed and cmd.yaw_rad is not None:
        yaw = turn_toward(yaw, cmd.yaw_rad, max_turn)
    if not armed:
        speed_cmd = 0.0
    s_new, ds = first_order_step(np.array([speed]), np.array([speed_cmd]), dt, tau,
                             limits.max_accel_xy_m_s2, limits.max_accel_xy_m_s2, norm=False)
    s = max(float(s_new[0]), 0.0)
    mid_yaw = state.yaw_rad + 0.5 * wrap_pi(yaw - state.yaw_rad)
    dist = max(float(ds[0]), 0.0)
    p = state.pos_ned_m + np.array([dist * math.cos(mid_yaw), dist * math.sin(mid_yaw), 0.0])
    p[2] = 0.0
    v_new = np.array([s * math.cos(yaw), s * math.sin(yaw), 0.0])
    return VehicleState(p, v_new, (v_new - v) / dt, yaw)


def sqrt_controller_speed(distance_m: float, gain_1_s: float, accel_m_s2: float) -> float:
    """Approach speed for a distance (ArduPilot's AC_PosControl ``sqrt_controller``):
    linear ``k d`` near the target, ``sqrt(2 a (d - a / (2 k^2)))`` beyond ``a / k^2``,
    so the vehicle can always stop at ``accel_m_s2``."""
    if accel_m_s2 <= 0.0:
        return gain_1_s * distance_m
    linear_m = accel_m_s2 / (gain_1_s * gain_1_s)
    if distance_m <= linear_m:
        return gain_1_s * distance_m
    return math.sqrt(2.0 * accel_m_s2 * (distance_m - 0.5 * linear_m))


def position_hold_velocity(target_ned_m: Vec, pos_ned_m: Vec, gain_1_s: float,
                           limits: VehicleLimits, vel_ff_ned_m_s: Vec | None = None) -> Vec:
    """Velocity command of the position loop: ``v = v_ff + s(|e|) e / |e|`` with ``s`` the
    sqrt controller (horizontal and vertical separately), clipped to the speed limits."""
    err = target_ned_m - pos_ned_m
    v = np.zeros(3)
    d_xy = float(np.hypot(err[0], err[1]))
    if d_xy > 0.0:
        v[:2] = err[:2] / d_xy * sqrt_controller_speed(d_xy, gain_1_s,
                                                       0.5 * limits.max_accel_xy_m_s2)
    d_z = abs(float(err[2]))
    if d_z > 0.0:
        v[2] = math.copysign(sqrt_controller_speed(
            d_z, gain_1_s, 0.5 * min(limits.max_accel_up_m_s2, limits.max_accel_down_m_s2)),
            err[2])
    if vel_ff_ned_m_s is not None:
        v = v + vel_ff_ned_m_s
    return limit_velocity(v, limits)


class GustProcess:
    """Seeded Ornstein-Uhlenbeck gust velocity, shape (3,), m/s.

    Exact discretisation: w' = w e^{-dt/T} + sigma sqrt(1 - e^{-2dt/T}) n, n ~ N(0, I);
    stationary standard deviation ``std_m_s`` per axis, correlation time ``tau_s``.
    """

    def __init__(self, std_m_s: float, tau_s: float, seed: int) -> None:
        self._std = std_m_s
        self._tau = tau_s
        self._rng = np.random.default_rng(seed)
        self._w = np.zeros(3)

    def step(self, dt: float) -> Vec:
        decay = math.exp(-dt / self._tau)
        noise = self._rng.standard_normal(3)
        self._w = self._w * decay + self._std * math.sqrt(1.0 - decay * decay) * noise
        return self._w.copy()


def with_position(state: VehicleState, pos_ned_m: object) -> VehicleState:
    return replace(state, pos_ned_m=vec3(pos_ned_m))
