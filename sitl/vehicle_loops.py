"""How each autopilot turns a velocity setpoint into the vehicle's motion (multicopters).

One :class:`VelocityLoop` per autopilot, stepped by ``sitl.dynamics.step_multicopter``;
each keeps its controller's state (integrator, shaped target, the vehicle's
acceleration). Local NED, SI units; ``v_ref`` is already clipped to the speed limits.

**PX4** (:class:`Px4VelocityLoop`). In OFFBOARD the setpoint reaches the position
controller as it is: ``FlightModeManager::start_flight_task`` runs no flight task for the
offboard navigation state, so neither ``MPC_ACC_HOR``/``MPC_ACC_HOR_MAX`` nor
``MPC_JERK_*`` shape it. ``PositionControl::_velocityControl`` (src/modules/mc_pos_control/
PositionControl/PositionControl.cpp) is a PID on the velocity error,
``a_sp = a_ff + P e + I int(e) - D a`` (the D term acts on the measured acceleration),
gains ``MPC_XY_VEL_{P,I,D}_ACC`` = 1.8, 0.4, 0.2 and ``MPC_Z_VEL_{P,I}_ACC`` = 4, 2; the
horizontal acceleration is limited only by the tilt, ``g tan(MPC_TILTMAX_AIR)`` (45 deg:
9.8 m/s^2), with PX4's tracking anti-windup ``e_int = e - (2 / P) (a_sp - a_lim)``. The
attitude follows with the time constant ``1 / MC_ROLL_P`` (6.5: 0.15 s). The vertical
acceleration is clipped to ``MPC_ACC_UP_MAX`` / ``MPC_ACC_DOWN_MAX`` (a simplification:
PX4 limits it by thrust only). Step response (1 m/s): 63 % at 0.65 s, ~10 % overshoot.

**ArduCopter** (:class:`ArduCopterVelocityLoop`). GUIDED velocity targets go through
``AC_PosControl::input_vel_accel_NE_cm`` (ArduCopter/mode_guided.cpp,
``velaccel_control_run``), which shapes a desired velocity with ``shape_vel_accel_xy``
(libraries/AP_Math/control.cpp): ``a_target = sqrt_controller(v_ref - v_des, J / A, J)``
limited to ``A``, plus the feed-forward, reached at jerk ``J``; ``A`` = ``WPNAV_ACCEL``
(2.5 m/s^2, set by ``ModeGuided::pva_control_start``), ``J`` = ``PSC_JERK_XY``
(5 m/s^3); vertically ``WPNAV_ACCEL_Z`` (1 m/s^2) and ``PSC_JERK_Z`` (5 m/s^3). The
vehicle tracks the desired velocity with the desired acceleration as feed-forward plus
``PSC_VELXY_P`` (2) / ``PSC_VELZ_P`` (5) on the velocity error, within the lean limit
``g tan(ANGLE_MAX)`` (30 deg), the attitude following with ``ATC_INPUT_TC`` (0.15 s).
Step response: 1 m/s 63 % at 0.72 s, 3 m/s at 1.05 s, 6 m/s at 1.77 s (the 2.5 m/s^2
limit), no overshoot.

The autopilot loops run with ``[autopilot.dynamics] model = "autopilot"``. The default,
:class:`FirstOrderLoop` (``dv/dt = (v_ref - v) / tau``, tau 0.3 s, acceleration clipped;
also the rovers'), is faster than both: 63 % at 0.30 s for 1 m/s, 0.40 s for 3 m/s.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sitl.params import ParamStore, VehicleLimits

Vec = NDArray[np.float64]
GRAVITY_M_S2 = 9.80665


def _norm(v: Vec) -> float:
    return math.sqrt(float(v @ v))


def clip_norm(v: Vec, limit: float) -> Vec:
    n = _norm(v)
    return v * (limit / n) if n > limit > 0.0 or (limit == 0.0 and n > 0.0) else v


def sqrt_controller(error: Vec, p: float, second_order_limit: float, dt: float) -> Vec:
    """ArduPilot's ``sqrt_controller`` (AP_Math/control.cpp) on a vector: linear
    ``p e`` within ``limit / p^2`` of zero, ``sqrt(2 limit (|e| - limit / (2 p^2)))``
    beyond, never more than ``|e| / dt`` (it would overshoot in one step)."""
    n = _norm(error)
    if n == 0.0:
        return np.zeros_like(error)
    linear = second_order_limit / (p * p)
    mag = p * n if n <= linear else math.sqrt(2.0 * second_order_limit * (n - 0.5 * linear))
    if dt > 0.0:
        mag = min(mag, n / dt)
    return error * (mag / n)


def first_order_step(v: Vec, v_inf: Vec, dt: float, tau: float, a_max_pos: float,
                     a_max_neg: float, norm: bool) -> tuple[Vec, Vec]:
    """One exact first-order step of a velocity group; returns (v_new, displacement).

    ``norm``: the limit is on the vector norm (``a_max_pos``); otherwise per component,
    ``a_max_pos`` for positive and ``a_max_neg`` for negative acceleration.
    """
    decay = math.exp(-dt / tau)
    v_exact = v_inf + (v - v_inf) * decay
    a = (v_exact - v) / dt
    a_clipped = clip_norm(a, a_max_pos) if norm else np.clip(a, -a_max_neg, a_max_pos)
    if np.allclose(a_clipped, a, rtol=0.0, atol=1e-12):
        # x(t) = x0 + v_inf t + (v0 - v_inf) tau (1 - exp(-t/tau))
        return v_exact, v_inf * dt + (v - v_inf) * tau * (1.0 - decay)
    return v + a_clipped * dt, v * dt + 0.5 * a_clipped * dt * dt


class VelocityLoop(ABC):
    """An autopilot's velocity controller with the vehicle's response (3-D, NED)."""

    @abstractmethod
    def reset(self, vel_ned_m_s: Vec) -> None:
        """Start from ``vel_ned_m_s`` with no acceleration and empty integrators."""

    @abstractmethod
    def step(self, v: Vec, v_ref: Vec, a_ff: Vec, dt: float,
             limits: VehicleLimits) -> tuple[Vec, Vec]:
        """Advance by ``dt``: (new velocity, displacement over the step)."""


class FirstOrderLoop(VelocityLoop):
    """``dv/dt = (v_ref + tau a_ff - v) / tau``, exact over a step unless the acceleration
    limits (horizontal norm; up and down apart) clip it."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s

    def reset(self, vel_ned_m_s: Vec) -> None:
        del vel_ned_m_s

    def step(self, v: Vec, v_ref: Vec, a_ff: Vec, dt: float,
             limits: VehicleLimits) -> tuple[Vec, Vec]:
        v_inf = v_ref + self.tau_s * a_ff
        v_xy, d_xy = first_order_step(v[:2], v_inf[:2], dt, self.tau_s,
                                      limits.max_accel_xy_m_s2, limits.max_accel_xy_m_s2,
                                      norm=True)
        v_z, d_z = first_order_step(v[2:], v_inf[2:], dt, self.tau_s,
                                    limits.max_accel_down_m_s2, limits.max_accel_up_m_s2,
                                    norm=False)
        return np.concatenate([v_xy, v_z]), np.concatenate([d_xy, d_z])


class _LaggedVehicle(VelocityLoop, ABC):
    """Shared part: the horizontal acceleration follows its command through a first-order
    attitude response; the vertical one is taken at once."""

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self._acc = np.zeros(3)

    def _respond(self, v: Vec, a_cmd: Vec, dt: float, tau_att_s: float) -> tuple[Vec, Vec]:
        a0 = self._acc
        a1 = a_cmd.copy()
        if tau_att_s > 0.0:
            a1[:2] = a_cmd[:2] + (a0[:2] - a_cmd[:2]) * math.exp(-dt / tau_att_s)
        self._acc = a1
        # acceleration taken as linear over the step
        return v + 0.5 * (a0 + a1) * dt, v * dt + (a0 / 3.0 + a1 / 6.0) * dt * dt


@dataclass(frozen=True, slots=True)
class _Px4Gains:
    p: Vec
    i: Vec
    d: Vec
    acc_xy_max: float
    tau_att_s: float

    @staticmethod
    def read(params: ParamStore) -> _Px4Gains:
        g = params.get
        p_xy, i_xy, d_xy = g("MPC_XY_VEL_P_ACC"), g("MPC_XY_VEL_I_ACC"), g("MPC_XY_VEL_D_ACC")
        return _Px4Gains(np.array([p_xy, p_xy, g("MPC_Z_VEL_P_ACC")]),
                         np.array([i_xy, i_xy, g("MPC_Z_VEL_I_ACC")]),
                         np.array([d_xy, d_xy, 0.0]),
                         GRAVITY_M_S2 * math.tan(math.radians(g("MPC_TILTMAX_AIR"))),
                         1.0 / g("MC_ROLL_P"))


@dataclass(frozen=True, slots=True)
class _ArduCopterGains:
    jerk_xy: float
    jerk_z: float
    p: Vec
    acc_lean_max: float
    tau_att_s: float

    @staticmethod
    def read(params: ParamStore) -> _ArduCopterGains:
        g = params.get
        return _ArduCopterGains(g("PSC_JERK_XY"), g("PSC_JERK_Z"),
                                np.array([g("PSC_VELXY_P"), g("PSC_VELXY_P"), g("PSC_VELZ_P")]),
                                GRAVITY_M_S2 * math.tan(math.radians(g("ANGLE_MAX") / 100.0)),
                                g("ATC_INPUT_TC"))


class Px4VelocityLoop(_LaggedVehicle):
    """PX4's multicopter velocity PID (see the module docstring)."""

    def __init__(self, params: ParamStore) -> None:
        super().__init__(params)
        self._int = np.zeros(3)
        self._gains: tuple[int, _Px4Gains] | None = None

    def gains(self) -> _Px4Gains:
        if self._gains is None or self._gains[0] != self.params.version:
            self._gains = (self.params.version, _Px4Gains.read(self.params))
        return self._gains[1]

    def reset(self, vel_ned_m_s: Vec) -> None:
        del vel_ned_m_s
        self._int = np.zeros(3)
        self._acc = np.zeros(3)

    def step(self, v: Vec, v_ref: Vec, a_ff: Vec, dt: float,
             limits: VehicleLimits) -> tuple[Vec, Vec]:
        k = self.gains()
        err = v_ref - v
        a_sp = a_ff + k.p * err + self._int - k.d * self._acc
        a_lim = a_sp.copy()
        a_lim[:2] = clip_norm(a_sp[:2], k.acc_xy_max)
        a_lim[2] = min(max(a_sp[2], -limits.max_accel_up_m_s2), limits.max_accel_down_m_s2)
        e_int = err.copy()
        e_int[:2] -= (2.0 / k.p[0]) * (a_sp[:2] - a_lim[:2])  # tracking anti-windup
        if a_lim[2] != a_sp[2] and err[2] * (a_sp[2] - a_lim[2]) > 0.0:
            e_int[2] = 0.0  # saturated vertically: stop integrating that way
        self._int = self._int + k.i * e_int * dt
        self._int[2] = min(max(self._int[2], -GRAVITY_M_S2), GRAVITY_M_S2)
        return self._respond(v, a_lim, dt, k.tau_att_s)


class ArduCopterVelocityLoop(_LaggedVehicle):
    """ArduCopter's jerk-limited velocity shaping and tracking (module docstring)."""

    def __init__(self, params: ParamStore) -> None:
        super().__init__(params)
        self._vel_des = np.zeros(3)
        self._acc_des = np.zeros(3)
        self._gains: tuple[int, _ArduCopterGains] | None = None

    def gains(self) -> _ArduCopterGains:
        if self._gains is None or self._gains[0] != self.params.version:
            self._gains = (self.params.version, _ArduCopterGains.read(self.params))
        return self._gains[1]

    def reset(self, vel_ned_m_s: Vec) -> None:
        self._vel_des = np.array(vel_ned_m_s, dtype=np.float64)
        self._acc_des = np.zeros(3)
        self._acc = np.zeros(3)

    def step(self, v: Vec, v_ref: Vec, a_ff: Vec, dt: float,
             limits: VehicleLimits) -> tuple[Vec, Vec]:
        k = self.gains()
        self._vel_des = self._vel_des + self._acc_des * dt  # update_vel_accel
        for axes, accel, jerk in ((slice(0, 2), limits.max_accel_xy_m_s2, k.jerk_xy),
                                  (slice(2, 3), limits.max_accel_up_m_s2, k.jerk_z)):
            target = clip_norm(sqrt_controller(v_ref[axes] - self._vel_des[axes],
                                               jerk / accel, jerk, dt), accel) + a_ff[axes]
            self._acc_des[axes] = self._acc_des[axes] + clip_norm(
                target - self._acc_des[axes], jerk * dt)  # shape_accel: jerk-limited
        a_cmd = self._acc_des + k.p * (self._vel_des - v)
        a_cmd[:2] = clip_norm(a_cmd[:2], k.acc_lean_max)
        return self._respond(v, a_cmd, dt, k.tau_att_s)
