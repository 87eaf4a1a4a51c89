"""Constant-acceleration Kalman filter: pure functions over numpy arrays.

State per track, ordered by axis (filterpy's ``order_by_dim=True``)::

    x = [p_n, v_n, a_n, p_e, v_e, a_e(, p_d, v_d, a_d)]      shape (3 * ndim,)

Each axis is a triple integrator driven by white-noise jerk of spectral density q, so the
exact discretisation over an interval dt is (per axis)::

    F1(dt) = [[1, dt, dt^2/2],       Q1(dt) = q * [[dt^5/20, dt^4/8, dt^3/6],
              [0,  1, dt    ],                     [dt^4/8,  dt^3/3, dt^2/2],
              [0,  0, 1     ]]                     [dt^3/6,  dt^2/2, dt    ]]

``Q1`` is filterpy's ``Q_continuous_white_noise(3, dt, q)`` (its coefficients are taken
from filterpy and evaluated vectorised). Predict and update are the textbook equations
written in numpy, because filterpy's ``predict``/``update`` functions cost about 100 us a
call here against about 15 us; the unit tests check all three against filterpy.
Because it is the exact discretisation, predicting over dt1 then dt2 equals predicting
over dt1 + dt2, so predictions to arbitrary tick times are consistent.
"""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_continuous_white_noise

from apf_mav.estimation.types import FloatArray

ORDER = 3  # position, velocity, acceleration per axis

# filterpy's Q_continuous_white_noise(3, dt, q) is q * C_ij * dt^(5 - i - j): take C from
# filterpy once (dt = 1, q = 1) and evaluate the polynomial vectorised below.
_Q_COEF = np.asarray(Q_continuous_white_noise(dim=ORDER, dt=1.0, spectral_density=1.0),
                     dtype=float)
_Q_POW = 5 - np.add.outer(np.arange(ORDER), np.arange(ORDER))


_EYE = {ORDER * n: np.eye(ORDER * n) for n in (1, 2, 3)}


def _block_diag(block: FloatArray, ndim: int) -> FloatArray:
    out = np.zeros((ORDER * ndim, ORDER * ndim))
    for axis in range(ndim):
        out[ORDER * axis:ORDER * (axis + 1), ORDER * axis:ORDER * (axis + 1)] = block
    return out


def transition(dt_s: float, ndim: int) -> FloatArray:
    """F(dt) of shape (3 ndim, 3 ndim): block-diagonal copies of F1(dt)."""
    f1 = np.array([[1.0, dt_s, 0.5 * dt_s * dt_s], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    return _block_diag(f1, ndim)


def process_noise(dt_s: float, ndim: int, jerk_psd: float) -> FloatArray:
    """Q(dt) of shape (3 ndim, 3 ndim): filterpy's continuous white-noise-jerk model."""
    return _block_diag(jerk_psd * _Q_COEF * float(dt_s) ** _Q_POW, ndim)


def transition_batch(dt_s: FloatArray) -> FloatArray:
    """Per-axis F1 for each interval: shape (m, 3, 3)."""
    m = dt_s.shape[0]
    f = np.zeros((m, ORDER, ORDER))
    f[:, 0, 0] = f[:, 1, 1] = f[:, 2, 2] = 1.0
    f[:, 0, 1] = f[:, 1, 2] = dt_s
    f[:, 0, 2] = 0.5 * dt_s * dt_s
    return f


def process_noise_batch(dt_s: FloatArray, jerk_psd: float) -> FloatArray:
    """Per-axis Q1 for each interval, shape (m, 3, 3): the same filterpy closed form."""
    return jerk_psd * _Q_COEF * dt_s[:, None, None] ** _Q_POW


def predict_one(x: FloatArray, p: FloatArray, dt_s: float, ndim: int,
                jerk_psd: float) -> tuple[FloatArray, FloatArray]:
    """Predict one track over ``dt_s`` >= 0: x = Fx, P = FPF' + Q (new arrays)."""
    f = transition(dt_s, ndim)
    # x = Fx ; P = FPF' + Q
    return f @ x, f @ p @ f.T + process_noise(dt_s, ndim, jerk_psd)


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
    """Residual y = z - Hx, S^-1 with S = HPH' + R, and d^2 = y' S^-1 y (Mahalanobis)."""
    y = z - h @ x
    s_inv = np.asarray(np.linalg.inv(h @ p @ h.T + r), dtype=np.float64)
    return y, s_inv, float(y @ s_inv @ y)


def apply_update(x: FloatArray, p: FloatArray, y: FloatArray, s_inv: FloatArray,
                 r: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The update from an innovation (y, S^-1) of :func:`innovation`, in Joseph form.

    K = PH'S^-1 ; x = x + Ky ; P = (I-KH)P(I-KH)' + KRK'
    """
    k = p @ h.T @ s_inv
    i_kh = _EYE[x.shape[0]] - k @ h
    p_new = i_kh @ p @ i_kh.T + k @ r @ k.T
    return x + k @ y, 0.5 * (p_new + p_new.T)  # keep P symmetric against round-off


def update_one(x: FloatArray, p: FloatArray, z: FloatArray, r: FloatArray,
               h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Kalman update, equal to filterpy's ``update(x, P, z, R, H)`` (the tests check)."""
    y, s_inv, _ = innovation(x, p, z, r, h)
    return apply_update(x, p, y, s_inv, r, h)
