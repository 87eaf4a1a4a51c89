"""Constant-acceleration Kalman filter: pure functions over numpy arrays.

State per track, ordered by axis (filterpy's ``order_by_dim=True``)::

    x = [p_n, v_n, a_n, p_e, v_e, a_e(, p_d, v_d, a_d)]      shape (3 * ndim,)

Each axis is a triple integrator driven by white-noise jerk of spectral density q, so the
exact discretisation over an interval dt is (per axis)::

    F1(dt) = [[1, dt, dt^2/2],       Q1(dt) = q * [[dt^5/20, dt^4/8, dt^3/6],
              [0,  1, dt    ],                     [dt^4/8,  dt^3/3, dt^2/2],
              [0,  0, 1     ]]                     [dt^3/6,  dt^2/2, dt    ]]

``Q1`` is filterpy's ``Q_continuous_white_noise(3, dt, q)``; :func:`process_noise_batch`
evaluates the same closed form for many intervals at once (the tests check the two agree).
Because it is the exact discretisation, predicting over dt1 then dt2 equals predicting
over dt1 + dt2, so predictions to arbitrary tick times are consistent.
"""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update

from apf_mav.estimation.types import FloatArray

ORDER = 3  # position, velocity, acceleration per axis


def transition(dt_s: float, ndim: int) -> FloatArray:
    """F(dt) of shape (3 ndim, 3 ndim): block-diagonal copies of F1(dt)."""
    f1 = np.array([[1.0, dt_s, 0.5 * dt_s * dt_s], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    return np.kron(np.eye(ndim), f1)


def process_noise(dt_s: float, ndim: int, jerk_psd: float) -> FloatArray:
    """Q(dt) of shape (3 ndim, 3 ndim), from filterpy's continuous white-noise model."""
    return np.asarray(Q_continuous_white_noise(dim=ORDER, dt=dt_s, spectral_density=jerk_psd,
                                               block_size=ndim), dtype=float)


def transition_batch(dt_s: FloatArray) -> FloatArray:
    """Per-axis F1 for each interval: shape (m, 3, 3)."""
    m = dt_s.shape[0]
    f = np.zeros((m, ORDER, ORDER))
    f[:, 0, 0] = f[:, 1, 1] = f[:, 2, 2] = 1.0
    f[:, 0, 1] = f[:, 1, 2] = dt_s
    f[:, 0, 2] = 0.5 * dt_s * dt_s
    return f


def process_noise_batch(dt_s: FloatArray, jerk_psd: float) -> FloatArray:
    """Per-axis Q1 for each interval, shape (m, 3, 3); same closed form as filterpy's."""
    d1, d2 = dt_s, dt_s**2
    d3, d4, d5 = d2 * dt_s, d2 * d2, d2 * d2 * dt_s
    q = np.empty((dt_s.shape[0], ORDER, ORDER))
    q[:, 0, 0] = d5 / 20.0
    q[:, 0, 1] = q[:, 1, 0] = d4 / 8.0
    q[:, 0, 2] = q[:, 2, 0] = d3 / 6.0
    q[:, 1, 1] = d3 / 3.0
    q[:, 1, 2] = q[:, 2, 1] = d2 / 2.0
    q[:, 2, 2] = d1
    return q * jerk_psd


def predict_one(x: FloatArray, p: FloatArray, dt_s: float, ndim: int,
                jerk_psd: float) -> tuple[FloatArray, FloatArray]:
    """Predict one track over ``dt_s`` >= 0 with filterpy: x = Fx, P = FPF' + Q."""
    x_new, p_new = kf_predict(x, p, transition(dt_s, ndim), process_noise(dt_s, ndim, jerk_psd))
    return np.asarray(x_new, dtype=float), np.asarray(p_new, dtype=float)


def predict_batch(x: FloatArray, p: FloatArray, dt_s: FloatArray, ndim: int,
                  jerk_psd: float) -> tuple[FloatArray, FloatArray]:
    """Predict m tracks at once, each over its own interval.

    Parameters
    ----------
    x : ndarray (m, 3 ndim)
    p : ndarray (m, 3 ndim, 3 ndim)
    dt_s : ndarray (m,)
        Intervals in seconds. A negative interval (a tick just before the last
        measurement, within the skew budget) moves the mean backwards and, to stay
        conservative, still adds Q(|dt|) to the covariance.

    Returns
    -------
    x, p : predicted arrays of the same shapes. The inputs are not modified.
    """
    m = x.shape[0]
    f1 = transition_batch(dt_s)
    q1 = process_noise_batch(np.abs(dt_s), jerk_psd)
    f = np.zeros((m, ORDER * ndim, ORDER * ndim))
    q = np.zeros_like(f)
    for axis in range(ndim):
        s = slice(ORDER * axis, ORDER * (axis + 1))
        f[:, s, s] = f1
        q[:, s, s] = q1
    # x = Fx ; P = FPF' + Q
    x_new = np.einsum("mij,mj->mi", f, x)
    p_new = f @ p @ np.swapaxes(f, 1, 2) + q
    return x_new, p_new


def measurement_matrix(ndim: int, derivatives: tuple[int, ...]) -> FloatArray:
    """H selecting the measured derivatives (0 = position, 1 = velocity, 2 = acceleration).

    Rows are ordered by derivative, then axis: z = [p_n, p_e, (p_d), v_n, v_e, ...].
    """
    h = np.zeros((len(derivatives) * ndim, ORDER * ndim))
    for row_block, k in enumerate(derivatives):
        for axis in range(ndim):
            h[row_block * ndim + axis, ORDER * axis + k] = 1.0
    return h


def innovation(x: FloatArray, p: FloatArray, z: FloatArray, r: FloatArray,
               h: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Residual y = z - Hx, its covariance S = HPH' + R, and d^2 = y' S^-1 y (Mahalanobis)."""
    y = z - h @ x
    s = h @ p @ h.T + r
    d2 = float(y @ np.linalg.solve(s, y))
    return y, s, d2


def update_one(x: FloatArray, p: FloatArray, z: FloatArray, r: FloatArray,
               h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Kalman update with filterpy (Joseph form, P = (I-KH)P(I-KH)' + KRK')."""
    x_new, p_new = kf_update(x, p, z, r, h)
    p_new = 0.5 * (p_new + p_new.T)  # keep P symmetric against round-off
    return np.asarray(x_new, dtype=float), np.asarray(p_new, dtype=float)
