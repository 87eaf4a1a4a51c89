"""The yardstick: a naive companion tick written from scratch, timed beside the real one.

What a competent newcomer would write in an afternoon with the same libraries, nothing of
``apf_mav`` used (issue 13 item 7), 3-D, the same sizes as the project's tick:

- **tracks**: one filterpy ``KalmanFilter`` per track (goal and every obstacle), a 9-state
  constant-acceleration model (per axis ``[p, v, a]``, ``Q`` from filterpy's
  ``Q_discrete_white_noise``), and *every tick* ``predict()`` then ``update(z)`` with a
  fresh position measurement (more work than the daemon's tick, which only predicts);
- **field**: Yin, Yin & Lin (2009) eqs. (16)-(18) with ``i = j = k = 2`` and
  (19)-(33) for spheres, in plain numpy vectorised over the obstacles, the explicit scheme
  ``a = F_last / m`` (eq. 5), the acceleration and speed limits;
- **setpoint**: a MAVLink 2 SET_POSITION_TARGET_LOCAL_NED (velocity + acceleration) with
  pymavlink's encoder, packed to bytes.

The yardstick for one Kalman update is filterpy's ``predict()`` + ``update()`` on one
track; for one track decode, ``json.loads`` and the fields to finite numpy arrays.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np

DT_S = 0.02
_MASS = 10.0
_GAINS = (3.0, 5.0, 4.0)            # alpha_q, alpha_v, alpha_a (the paper's Fig. 12)
_ETAS = (12.0, 15.0, 15.0)          # eta_1, eta_2, eta_3
_RHO_0 = 4.0
_R_ROB = 0.5
_V_MAX, _A_MAX = 5.0, 3.0


def _kalman(z0: np.ndarray) -> Any:
    from filterpy.common import Q_discrete_white_noise
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=9, dim_z=3)
    one = np.array([[1.0, DT_S, 0.5 * DT_S * DT_S], [0.0, 1.0, DT_S], [0.0, 0.0, 1.0]])
    kf.F = np.kron(np.eye(3), one)
    kf.H = np.zeros((3, 9))
    kf.H[0, 0] = kf.H[1, 3] = kf.H[2, 6] = 1.0
    kf.Q = Q_discrete_white_noise(dim=3, dt=DT_S, var=0.5, block_size=3)
    kf.R = np.eye(3) * 0.04
    kf.P = np.eye(9)
    kf.x = np.zeros(9)
    kf.x[[0, 3, 6]] = z0
    return kf


def yin_field(q: np.ndarray, v: np.ndarray, a: np.ndarray, goal: np.ndarray,
              obs: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """The total force: attraction (34) plus the sum of the repulsions (30)-(33).

    ``goal`` (3, n): position, velocity, acceleration rows; ``obs`` (m, 3, n) the same per
    obstacle centre; ``radii`` (m,).
    """
    aq, av, aa = _GAINS
    force = 2.0 * aq * (goal[0] - q) + 2.0 * av * (goal[1] - v) + 2.0 * aa * (goal[2] - a)
    if obs.shape[0] == 0:
        return force
    rel = q - obs[:, 0]                                  # centre -> robot
    dist = np.linalg.norm(rel, axis=1)
    e_or = rel / dist[:, None]
    q_obs = obs[:, 0] + radii[:, None] * e_or            # closest boundary point
    rho = np.linalg.norm(q - q_obs, axis=1)
    e_ro = -e_or
    dv = v - obs[:, 1]
    da = a - obs[:, 2]
    v_ro = np.einsum("ij,ij->i", dv, e_ro)
    a_ro = np.einsum("ij,ij->i", da, e_ro)
    gap = rho - _R_ROB
    on = (gap <= _RHO_0) & (v_ro > 0.0) & (gap > 0.0)
    if not np.any(on):
        return force
    e1, e2, e3 = _ETAS
    v_perp = dv - v_ro[:, None] * e_ro
    a_perp = da - a_ro[:, None] * e_ro
    safe_gap = np.where(on, gap, 1.0)
    rep = (e1 / safe_gap[:, None] ** 2 + e2) * e_or + e2 * v_perp / rho[:, None]
    acc_on = (a_ro > 0.0)[:, None]
    rep = rep + np.where(acc_on, e3 * a_perp / rho[:, None] + e3 * e_or, 0.0)
    return force + np.sum(rep[on], axis=0)


class NaiveTick:
    """The naive tick over ``n_obstacles`` sphere obstacles (see the module docstring)."""

    def __init__(self, n_obstacles: int, seed: int = 7) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        rng = np.random.default_rng(seed)
        self._pos = rng.uniform(-50.0, 50.0, size=(n_obstacles, 3))
        self._vel = rng.uniform(-2.0, 2.0, size=(n_obstacles, 3))
        self._goal0 = np.array([20.0, 5.0, -10.0])
        self._filters = [_kalman(self._goal0)] + [_kalman(p) for p in self._pos]
        self._radii = np.full(n_obstacles, 0.5)
        self._noise = rng.normal(0.0, 0.05, size=(256, 3))
        self._q = np.zeros(3)
        self._v = np.zeros(3)
        self._f_last = np.zeros(3)
        self._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
        self._frame = mavlink2.MAV_FRAME_LOCAL_NED

    def __call__(self, k: int) -> bytes:
        t = k * DT_S
        z_noise = self._noise[k % len(self._noise)]
        states = np.empty((len(self._filters), 9))
        for i, kf in enumerate(self._filters):
            truth = self._goal0 if i == 0 else self._pos[i - 1] + self._vel[i - 1] * t
            kf.predict()
            kf.update(truth + z_noise)
            states[i] = kf.x
        per_axis = states.reshape(-1, 3, 3).transpose(0, 2, 1)   # (tracks, p/v/a, xyz)
        a = self._f_last / _MASS
        force = yin_field(self._q, self._v, a, per_axis[0], per_axis[1:], self._radii)
        self._f_last = force
        acc = force / _MASS
        norm = float(np.linalg.norm(acc))
        if norm > _A_MAX:
            acc = acc * (_A_MAX / norm)
        vel = self._v + acc * DT_S
        speed = float(np.linalg.norm(vel))
        if speed > _V_MAX:
            vel = vel * (_V_MAX / speed)
        msg = self._mav.set_position_target_local_ned_encode(
            (20 * k) & 0xFFFFFFFF, 1, 1, self._frame, 3079, 0.0, 0.0, 0.0,
            float(vel[0]), float(vel[1]), float(vel[2]), float(acc[0]), float(acc[1]),
            float(acc[2]), 0.0, 0.0)
        return bytes(msg.pack(self._mav))


def naive_kf_update() -> Callable[[int], None]:
    """filterpy's predict + update of one track, per call."""
    kf = _kalman(np.zeros(3))
    noise = np.random.default_rng(3).normal(0.0, 0.05, size=(256, 3))

    def one(k: int) -> None:
        kf.predict()
        kf.update(np.array([0.1 * k * DT_S, 0.0, 0.0]) + noise[k % 256])

    return one


def naive_decode(payload: bytes) -> Callable[[int], None]:
    """``json.loads`` and the fields to finite numpy arrays, per call."""

    def one(_k: int) -> None:
        msg = json.loads(payload)
        pos = np.asarray(msg["position"], float)
        vel = np.asarray(msg.get("velocity", (0.0, 0.0, 0.0)), float)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
                and math.isfinite(float(msg["stamp"]))):
            raise ValueError("non-finite track")

    return one
