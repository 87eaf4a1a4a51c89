"""The mock autopilot's guidance: the velocity command of each behaviour (pure functions).

Positions are held with ArduPilot's square-root controller (``dynamics.position_hold_
velocity``); takeoff climbs at the takeoff speed and brakes into the altitude; landing
descends at the land speed holding the horizontal position; return climbs to the return
altitude, flies home and lands (a rover drives home and stops). Setpoints are followed
per axis: a position (with any velocity as feed-forward), else a velocity, else the
acceleration alone, else the axis holds where the vehicle was when the setpoint came.
"""

from __future__ import annotations

import numpy as np

from sitl import dynamics as dyn
from sitl.dynamics import MotionCommand, Vec
from sitl.params import VehicleLimits
from sitl.setpoints import Setpoint

HOME_RADIUS_M = 0.5  # return: this close to home horizontally, land (or stop)


def hold(target: Vec, pos: Vec, gain: float, lim: VehicleLimits) -> MotionCommand:
    return MotionCommand(dyn.position_hold_velocity(target, pos, gain, lim), np.zeros(3))


def takeoff(hold_xy: Vec, alt_m: float, pos: Vec, gain: float,
            lim: VehicleLimits) -> MotionCommand:
    """Climb to ``alt_m`` above home over ``hold_xy``, braking into the altitude."""
    target = np.array([hold_xy[0], hold_xy[1], -alt_m])
    v = dyn.position_hold_velocity(target, pos, gain, lim)
    to_go = max(alt_m + pos[2], 0.0)
    brake = 0.5 * lim.max_accel_down_m_s2  # stops the climb at the altitude
    v[2] = -min(lim.takeoff_speed_m_s, dyn.sqrt_controller_speed(to_go, gain, brake))
    return MotionCommand(v, np.zeros(3))


def land(hold_target: Vec, pos: Vec, gain: float, lim: VehicleLimits) -> MotionCommand:
    v = dyn.position_hold_velocity(hold_target, pos, gain, lim)
    v[2] = lim.land_speed_m_s
    return MotionCommand(v, np.zeros(3))


def follow(sp: Setpoint, pos: Vec, vel: Vec, gain: float, lim: VehicleLimits) -> MotionCommand:
    """Follow a setpoint axis by axis (see the module docstring)."""
    has_pos = np.isfinite(sp.pos_ned_m)
    has_vel = np.isfinite(sp.vel_ned_m_s)
    has_acc = np.isfinite(sp.acc_ned_m_s2)
    keep = ~has_pos & ~has_vel & ~has_acc  # nothing given on this axis: hold it
    target = np.where(has_pos, sp.pos_ned_m, np.where(keep, sp.hold_pos_ned_m, pos))
    v_pos = dyn.position_hold_velocity(target, pos, gain, lim)
    ff = np.where(has_vel, sp.vel_ned_m_s, 0.0)
    v = np.where(has_pos | keep, v_pos + ff, np.where(has_vel, sp.vel_ned_m_s, vel))
    acc = np.where(has_acc, sp.acc_ned_m_s2, 0.0)
    return MotionCommand(dyn.limit_velocity(v, lim), acc, sp.yaw_rad, sp.yaw_rate_rad_s)


def rtl(pos: Vec, gain: float, lim: VehicleLimits, is_copter: bool) -> MotionCommand:
    """Return to home (0, 0): climb first to the return altitude, fly home, land."""
    home_dist = float(np.hypot(pos[0], pos[1]))
    if not is_copter:
        if home_dist < HOME_RADIUS_M:
            return MotionCommand.stop()
        return hold(np.zeros(3), pos, gain, lim)
    if home_dist < HOME_RADIUS_M:
        return land(np.array([0.0, 0.0, pos[2]]), pos, gain, lim)
    alt = max(lim.rtl_alt_m, -pos[2])
    if -pos[2] < lim.rtl_alt_m - 0.5:  # climb first
        target = np.array([pos[0], pos[1], -alt])
    else:
        target = np.array([0.0, 0.0, -alt])
    return hold(target, pos, gain, lim)
