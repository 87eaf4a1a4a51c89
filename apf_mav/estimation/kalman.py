"""Constant-acceleration Kalman filter, per axis and vectorised over tracks.

Each axis is a triple integrator ``[p, v, a]`` driven by white-noise jerk of spectral
density q, so the exact discretisation over an interval dt is (per axis)::

    F1(dt) = [[1, dt, dt^2/2],       Q1(dt) = q * [[dt^5/20, dt^4/8, dt^3/6],
              [0,  1, dt    ],                     [dt^4/8,  dt^3/3, dt^2/2],
              [0,  0, 1     ]]                     [dt^3/6,  dt^2/2, dt    ]]

``Q1`` is filterpy's ``Q_continuous_white_noise(3, dt, q)`` (the coefficients are written
out here so that the daemon does not import filterpy, whose package import pulls in
scipy.stats; the tests check them against filterpy). Because it is the exact
discretisation, predicting over dt1 then dt2 equals predicting over dt1 + dt2.

**Separability.** The model, the prior and the measurement noise are the same on every
axis (a message carries one ``position_std`` for all axes), so the filterpy state
``x = [p_n, v_n, a_n, p_e, v_e, a_e(, p_d, v_d, a_d)]`` with covariance ``P`` keeps
``P = I_ndim (x) P1``: one 3x3 block shared by all axes. The table therefore stores per
track ``x`` as ``(ndim, 3)`` and ``P1`` as ``(3, 3)``, and every function here works on
stacks of m tracks: ``x (m, ndim, 3)``, ``p (m, 3, 3)``. The results equal filterpy's
``predict``/``update`` on the full matrices (tests/unit/test_kalman.py). A future
measurement with different noise per axis would need ``p (m, ndim, 3, 3)``.
"""

from __future__ import annotations

import numpy as np

from apf_mav.estimation.types import FloatArray

ORDER = 3  # position, velocity, acceleration per axis

#: filterpy's Q_continuous_white_noise(3, dt, q) is q * Q_COEF * dt ** Q_POW.
Q_COEF = np.array([[1.0 / 20.0, 1.0 / 8.0, 1.0 / 6.0],
                   [1.0 / 8.0, 1.0 / 3.0, 1.0 / 2.0],
                   [1.0 / 6.0, 1.0 / 2.0, 1.0]])
Q_POW = 5 - np.add.outer(np.arange(ORDER), np.arange(ORDER))
# the same as plain Python numbers, for the float path (numpy scalars are slow)
_Q_COEF_LISTS: list[list[float]] = Q_COEF.tolist()
_Q_POW_LISTS: list[list[int]] = Q_POW.tolist()


def transition_batch(dt_s: FloatArray) -> FloatArray:
    """Per-axis F1 for each interval: shape (m, 3, 3)."""
    m = dt_s.shape[0]
    f = np.zeros((m, ORDER, ORDER))
    f[:, 0, 0] = f[:, 1, 1] = f[:, 2, 2] = 1.0
    f[:, 0, 1] = f[:, 1, 2] = dt_s
    f[:, 0, 2] = 0.5 * dt_s * dt_s
    return f


def process_noise_batch(dt_s: FloatArray, jerk_psd: float) -> FloatArray:
    """Per-axis Q1 for each interval, shape (m, 3, 3): filterpy's closed form."""
    return jerk_psd * Q_COEF * dt_s[:, None, None] ** Q_POW


def _block_diag(block: FloatArray, ndim: int) -> FloatArray:
    return np.asarray(np.kron(np.eye(ndim), block), dtype=np.float64)


def transition(dt_s: float, ndim: int) -> FloatArray:
    """Full F(dt) of shape (3 ndim, 3 ndim), filterpy's state order (for reference/tests)."""
    return _block_diag(transition_batch(np.array([float(dt_s)]))[0], ndim)


def process_noise(dt_s: float, ndim: int, jerk_psd: float) -> FloatArray:
    """Full Q(dt) of shape (3 ndim, 3 ndim): filterpy's continuous white-noise-jerk model."""
    return _block_diag(process_noise_batch(np.array([float(dt_s)]), jerk_psd)[0], ndim)


def measurement_matrix(ndim: int, derivatives: tuple[int, ...]) -> FloatArray:
    """Full H selecting the measured derivatives (0 = position, 1 = velocity, 2 = acc.).

    Rows are ordered by derivative, then axis: z = [p_n, p_e, (p_d), v_n, v_e, ...].
    """
    h = np.zeros((len(derivatives) * ndim, ORDER * ndim))
    for row_block, k in enumerate(derivatives):
        for axis in range(ndim):
            h[row_block * ndim + axis, ORDER * axis + k] = 1.0
    return h


def to_full(x: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """One track's per-axis ``x (ndim, 3)`` and ``p (3, 3)`` as filterpy's full state."""
    return x.reshape(-1).copy(), _block_diag(p, x.shape[0])


def predict(x: FloatArray, p: FloatArray, dt_s: FloatArray,
            jerk_psd: float) -> tuple[FloatArray, FloatArray]:
    """Predict m tracks, each over its own interval: x = F x, P = F P F' + Q.

    ``x (m, ndim, 3)``, ``p (m, 3, 3)``, ``dt_s (m,)``. A negative interval (a tick just
    before the last measurement, within the skew budget) moves the mean backwards and,
    to stay conservative, still adds Q(|dt|). New arrays; the inputs are not modified.
    F P F' is formed by row then column operations (F is unit upper triangular), which
    costs a handful of vector operations instead of batched 3x3 matrix products.
    """
    t = dt_s[:, None]
    h = 0.5 * t * t
    a = p.copy()                       # F P: rows
    a[:, 0, :] += t * p[:, 1, :] + h * p[:, 2, :]
    a[:, 1, :] += t * p[:, 2, :]
    p_new = a.copy()                   # (F P) F': columns
    p_new[:, :, 0] += t * a[:, :, 1] + h * a[:, :, 2]
    p_new[:, :, 1] += t * a[:, :, 2]
    p_new += process_noise_batch(np.abs(dt_s), jerk_psd)
    return predict_mean(x, dt_s), p_new


def predict_mean(x: FloatArray, dt_s: FloatArray) -> FloatArray:
    """Only the predicted mean (m, ndim, 3), in closed form (cheaper than :func:`predict`)."""
    dt = dt_s[:, None]
    out = np.empty_like(x)
    out[:, :, 2] = x[:, :, 2]
    out[:, :, 1] = x[:, :, 1] + x[:, :, 2] * dt
    out[:, :, 0] = x[:, :, 0] + x[:, :, 1] * dt + 0.5 * x[:, :, 2] * dt * dt
    return out


def predict_position_variance(p: FloatArray, dt_s: FloatArray, jerk_psd: float) -> FloatArray:
    """Only the predicted position variance per axis, (m,): ``(F P F' + Q)[0, 0]``."""
    f0 = np.stack([np.ones_like(dt_s), dt_s, 0.5 * dt_s * dt_s], axis=1)
    return np.einsum("mi,mij,mj->m", f0, p, f0) + jerk_psd * np.abs(dt_s) ** 5 / 20.0


def _inverse(s: FloatArray) -> FloatArray:
    """Inverse of each (k, k) matrix of ``s (m, k, k)``, k <= 3, by the adjugate (closed
    form, the same operations as :func:`_inverse_floats`)."""
    k = s.shape[1]
    out = np.empty_like(s)
    if k == 1:
        out[:, 0, 0] = 1.0 / s[:, 0, 0]
        return out
    if k == 2:
        det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
        out[:, 0, 0], out[:, 0, 1] = s[:, 1, 1] / det, -s[:, 0, 1] / det
        out[:, 1, 0], out[:, 1, 1] = -s[:, 1, 0] / det, s[:, 0, 0] / det
        return out
    c = np.empty_like(s)  # cofactors
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            c[:, i, j] = s[:, i1, j1] * s[:, i2, j2] - s[:, i1, j2] * s[:, i2, j1]
    det = s[:, 0, 0] * c[:, 0, 0] + s[:, 0, 1] * c[:, 0, 1] + s[:, 0, 2] * c[:, 0, 2]
    for i in range(3):
        for j in range(3):
            out[:, i, j] = c[:, j, i] / det
    return out


def _inverse_floats(s: list[list[float]]) -> list[list[float]]:
    """:func:`_inverse` of one matrix in plain floats (same operations, same bits)."""
    k = len(s)
    if k == 1:
        return [[1.0 / s[0][0]]]
    if k == 2:
        det = s[0][0] * s[1][1] - s[0][1] * s[1][0]
        return [[s[1][1] / det, -s[0][1] / det], [-s[1][0] / det, s[0][0] / det]]
    c = [[s[(i + 1) % 3][(j + 1) % 3] * s[(i + 2) % 3][(j + 2) % 3]
          - s[(i + 1) % 3][(j + 2) % 3] * s[(i + 2) % 3][(j + 1) % 3] for j in range(3)]
         for i in range(3)]
    det = s[0][0] * c[0][0] + s[0][1] * c[0][1] + s[0][2] * c[0][2]
    return [[c[j][i] / det for j in range(3)] for i in range(3)]


def update(x: FloatArray, p: FloatArray, z: FloatArray, r_var: FloatArray,
           derivatives: tuple[int, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Kalman update of m tracks that measured the same derivatives, in Joseph form.

    Parameters
    ----------
    x : (m, ndim, 3), p : (m, 3, 3)
        Predicted states.
    z : (m, ndim, k)
        Measured values per axis, one column per entry of ``derivatives``.
    r_var : (m, k)
        Measurement variance of each derivative (the same on every axis).
    derivatives : tuple of k ints
        Measured derivatives (0 = position, 1 = velocity, 2 = acceleration).

    Returns
    -------
    x, p, d2
        Updated states and each track's squared Mahalanobis distance of the innovation,
        ``d2 = sum over axes of y' S^-1 y`` (the full-state d^2 with ndim * k degrees of
        freedom). As filterpy: K = P H' S^-1, x += K y, P = (I-KH) P (I-KH)' + K R K'.
        H selects rows, so every product is a sum of k outer products (broadcasts, no
        batched matrix products), S^-1 is the closed-form inverse, and every sum runs in
        a fixed order: :func:`predict_update` gives the same bits for one track.
    """
    d = list(derivatives)
    nk, n = len(d), x.shape[1]
    y = z - x[:, :, d]                                    # (m, ndim, k)
    s = p[:, d][:, :, d].copy()
    for j in range(nk):
        s[:, j, j] += r_var[:, j]
    s_inv = _inverse(s)
    gram = y[:, 0, :, None] * y[:, 0, None, :]
    for a in range(1, n):
        gram = gram + y[:, a, :, None] * y[:, a, None, :]
    d2 = np.zeros(x.shape[0])
    for j in range(nk):
        for i in range(nk):
            d2 = d2 + s_inv[:, j, i] * gram[:, j, i]
    ph = p[:, :, d]                                       # P H'    (m, 3, k)
    k = ph[:, :, 0, None] * s_inv[:, None, 0, :]
    for j in range(1, nk):
        k = k + ph[:, :, j, None] * s_inv[:, None, j, :]  # K = P H' S^-1 (m, 3, k)
    x_new = x.copy()
    for j in range(nk):
        x_new += y[:, :, j, None] * k[:, None, :, j]
    hp = p[:, d, :]                                       # H P     (m, k, 3)
    m_ = p.copy()                                         # (I - K H) P
    for j in range(nk):
        m_ -= k[:, :, j, None] * hp[:, None, j, :]
    mh = m_[:, :, d]                                      # ((I-KH) P) H'
    p_new = m_.copy()                                     # ((I-KH) P) (I-KH)' + K R K'
    for j in range(nk):
        p_new -= mh[:, :, j, None] * k[:, None, :, j]
        p_new += (r_var[:, j, None, None] * k[:, :, j, None]) * k[:, None, :, j]
    return x_new, 0.5 * (p_new + np.swapaxes(p_new, 1, 2)), d2


def predict_update(x: list[list[float]], p: list[list[float]], dt: float,
                   z: list[list[float]], r: list[float], derivatives: tuple[int, ...],
                   jerk_psd: float) -> tuple[list[list[float]], list[list[float]], float]:
    """One track: :func:`predict` then :func:`update` in plain floats (the single-
    measurement path: numpy's per-call overhead dominates at m = 1).

    ``x`` is ``ndim`` lists ``[p, v, a]``, ``p`` the 3x3 block as nested lists, ``z`` per
    axis the measured values (one per derivative), ``r`` their variances. Every operation
    runs in the order of the vectorised functions, so both give the same floats (tests
    check bit equality). Returns the updated ``(x, p, d2)``.
    """
    t, h, ad = dt, 0.5 * dt * dt, abs(dt)
    (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = p
    a0 = [p00 + (t * p10 + h * p20), p01 + (t * p11 + h * p21), p02 + (t * p12 + h * p22)]
    a1 = [p10 + t * p20, p11 + t * p21, p12 + t * p22]
    a2 = [p20, p21, p22]
    q = [[jerk_psd * c * ad ** e for c, e in zip(cs, es, strict=True)]
         for cs, es in zip(_Q_COEF_LISTS, _Q_POW_LISTS, strict=True)]
    pp = [[a[0] + (t * a[1] + h * a[2]) + q[i][0], a[1] + t * a[2] + q[i][1], a[2] + q[i][2]]
          for i, a in enumerate((a0, a1, a2))]
    xp = [[x0 + x1 * t + 0.5 * x2 * t * t, x1 + x2 * t, x2] for x0, x1, x2 in x]
    d, nk = derivatives, len(derivatives)
    y = [[za[j] - xa[d[j]] for j in range(nk)] for za, xa in zip(z, xp, strict=True)]
    s = [[pp[d[i]][d[j]] + (r[i] if i == j else 0.0) for j in range(nk)] for i in range(nk)]
    s_inv = _inverse_floats(s)
    gram = [[y[0][i] * y[0][j] for j in range(nk)] for i in range(nk)]
    for ya in y[1:]:
        gram = [[gram[i][j] + ya[i] * ya[j] for j in range(nk)] for i in range(nk)]
    d2 = 0.0
    for j in range(nk):
        for i in range(nk):
            d2 = d2 + s_inv[j][i] * gram[j][i]
    k = [[pp[i][d[0]] * s_inv[0][c] for c in range(nk)] for i in range(3)]
    for j in range(1, nk):
        k = [[k[i][c] + pp[i][d[j]] * s_inv[j][c] for c in range(nk)] for i in range(3)]
    x_new = [list(xa) for xa in xp]
    for j in range(nk):
        x_new = [[xa[i] + ya[j] * k[i][j] for i in range(3)]
                 for xa, ya in zip(x_new, y, strict=True)]
    m_ = [list(row) for row in pp]
    for j in range(nk):
        m_ = [[m_[i][c] - k[i][j] * pp[d[j]][c] for c in range(3)] for i in range(3)]
    mh = [[m_[i][d[j]] for j in range(nk)] for i in range(3)]
    pn = m_
    for j in range(nk):
        pn = [[(pn[i][c] - mh[i][j] * k[c][j]) + (r[j] * k[i][j]) * k[c][j] for c in range(3)]
              for i in range(3)]
    p_new = [[0.5 * (pn[i][c] + pn[c][i]) for c in range(3)] for i in range(3)]
    return x_new, p_new, d2
