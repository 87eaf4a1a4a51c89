"""The setpoint's heading by the ``[yaw]`` policy, rate limited (pure, one object per tick).

:class:`YawPolicy` turns the policy into a heading target each tick: the *desired*
heading (the held one, the goal's bearing, the commanded velocity's direction, or a
fixed one), then the *commanded* heading: the vehicle's own heading (ATTITUDE.yaw) moved
toward the desired one by at most ``max_rate_deg_s * dt`` the short way round. So taking
the vehicle never makes it snap round, and a target never runs ahead of a vehicle that
cannot turn yet (on the ground) to be caught up at the autopilot's own, faster rate. Rovers get
no yaw (PX4's rover ignores it, ArduPilot's steers along the velocity: PROTOCOL.md), and
nothing is sent before the vehicle's heading is known.
"""

from __future__ import annotations

import math

import numpy as np

from apf_mav.companion.interop_sections import YawSection
from apf_mav.io.mavlink.types import YawTarget


def wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def turn_toward(from_rad: float, to_rad: float, max_step_rad: float) -> float:
    """``from_rad`` moved toward ``to_rad`` the short way by at most ``max_step_rad``."""
    step = wrap_pi(to_rad - from_rad)
    return wrap_pi(from_rad + max(-max_step_rad, min(max_step_rad, step)))


class YawPolicy:
    """Heading targets for one vehicle (see the module docstring).

    Call :meth:`target` on every tick that sends a setpoint and :meth:`release` when the
    stream ends (the next engagement holds the heading it then finds).
    """

    def __init__(self, section: YawSection, rover: bool) -> None:
        self.section = section
        self.enabled = section.mode != "off" and not rover
        self._max_rate = math.radians(section.max_rate_deg_s)
        self._cmd: float | None = None    # the last commanded heading (rad)
        self._hold: float | None = None   # the heading held / last desired
        self._last_s: float | None = None

    def release(self) -> None:
        """The setpoint stream ended: forget the commanded and held headings."""
        self._cmd = self._hold = self._last_s = None

    def target(self, now_s: float, yaw_rad: float | None, pos_ned_m: np.ndarray,
               goal_pos_ned_m: np.ndarray | None, vel_cmd_ned_m_s: np.ndarray,
               ) -> YawTarget | None:
        """This tick's heading target, or None (off, a rover, heading not yet known).

        ``now_s`` monotonic seconds; ``yaw_rad`` the vehicle's heading (ATTITUDE, None if
        unknown); positions and the commanded velocity in local NED.
        """
        if not self.enabled:
            return None
        if self._cmd is None:
            if yaw_rad is None:
                return None
            self._cmd = self._hold = wrap_pi(yaw_rad)
        desired = self._desired(pos_ned_m, goal_pos_ned_m, vel_cmd_ned_m_s)
        dt = 0.0 if self._last_s is None else max(0.0, now_s - self._last_s)
        self._last_s = now_s
        # one step from where the vehicle points (the last command while its heading is
        # unknown): the target never runs ahead of a vehicle that cannot turn yet (on the
        # ground), so the vehicle's own turn never exceeds the limit
        base = self._cmd if yaw_rad is None else wrap_pi(yaw_rad)
        self._cmd = turn_toward(base, desired, self._max_rate * dt)
        return YawTarget(yaw_rad=self._cmd)

    def _desired(self, pos: np.ndarray, goal: np.ndarray | None, vel: np.ndarray) -> float:
        s = self.section
        held = self._hold if self._hold is not None else 0.0
        if s.mode == "fixed":
            return wrap_pi(math.radians(s.fixed_deg))
        if s.mode == "face_goal" and goal is not None:
            dn, de = float(goal[0] - pos[0]), float(goal[1] - pos[1])
            if math.hypot(dn, de) > s.min_distance_m:
                self._hold = math.atan2(de, dn)
        elif s.mode == "face_velocity" and math.hypot(float(vel[0]), float(vel[1])) \
                > s.min_speed_m_s:
            self._hold = math.atan2(float(vel[1]), float(vel[0]))
        return self._hold if self._hold is not None else held
