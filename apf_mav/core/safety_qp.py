"""The safety filter's small QP: ``min w |u - u_nom|^2`` over linear rows and two balls.

``n . u >= mu`` rows (optionally with slack), the acceleration ball ``|u| <= a_max`` and
the speed ball ``|v + u T| <= R_v`` (``R_v = max(v_max, |v| - a_max T / 2)``). The
balls enter as tangent cuts (Kelley's cutting planes): solve with the cuts so far, cut
each ball the iterate leaves at the iterate's radial projection (radius shrunk by 1e-7
so the cuts close in from outside), until the iterate is inside both. Each step is a
dense QP in 2-3 variables (plus one slack per row) solved by DAQP (Arnström, Bemporad &
Axehill 2022, doi 10.1109/TAC.2022.3176430), a few microseconds each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import daqp
import numpy as np

Array = np.ndarray
_INF = 1e30          # DAQP's infinity
_SHRINK = 1.0 - 1e-7
_MAX_CUT_ROUNDS = 12
_ROW_TOL = 1e-9


def _directions(n: int) -> Array:
    """Unit directions for the first outer polygon/polyhedron of the acceleration ball:
    8 in 2-D (an octagon), 14 in 3-D (the cube's faces and corners)."""
    if n == 2:
        ang = np.arange(8) * (np.pi / 4.0)
        return np.stack([np.cos(ang), np.sin(ang)], axis=1)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)],
                       dtype=np.float64) / math.sqrt(3.0)
    return np.vstack([np.eye(3), -np.eye(3), corners])


_DIRECTIONS = {2: _directions(2), 3: _directions(3)}


@dataclass(frozen=True, slots=True)
class LimitBalls:
    """The acceleration and speed limits in acceleration space, and a point inside both.

    ``|u| <= a_max``; ``|u - centre| <= radius`` with ``centre = -v / T`` and
    ``radius = R_v / T``; ``interior`` is strictly inside both (``-v/T`` scaled to at most
    ``0.75 a_max``).
    """

    a_max: float
    centre: Array
    radius: float
    interior: Array

    @classmethod
    def make(cls, v: Array, dt: float, a_max: float, v_max: float) -> LimitBalls:
        speed = math.sqrt(float(v @ v))
        r_v = max(v_max, speed - 0.5 * a_max * dt)
        interior = np.zeros_like(v) if speed == 0.0 else -v / speed * min(speed / dt,
                                                                         0.75 * a_max)
        return cls(a_max, -v / dt, r_v / dt, interior)

    def contains(self, u: Array) -> bool:
        w = u - self.centre
        return (math.sqrt(float(u @ u)) <= self.a_max
                and math.sqrt(float(w @ w)) <= self.radius)

    def into(self, u: Array) -> Array:
        """``u`` if inside both balls, else the last point inside both on the segment
        from ``interior`` to ``u``."""
        u = np.asarray(u, dtype=np.float64)
        if self.contains(u):
            return u
        e = u - self.interior
        t = 1.0
        for c, r in ((np.zeros_like(u), self.a_max), (self.centre, self.radius)):
            w = self.interior - c
            qa, qb, qc = float(e @ e), float(w @ e), float(w @ w) - r * r
            if qa > 0.0:  # qc < 0: interior strictly inside, one positive root
                t = min(t, (-qb + math.sqrt(qb * qb - qa * qc)) / qa)
        out = np.asarray(self.interior + (t * (1.0 - 1e-12)) * e)
        return out if self.contains(out) else self.interior.copy()


def one_row(u_nom: Array, normal: Array, mu: float, a_max: float) -> Array:
    """``argmin |u - u_nom|^2`` s.t. ``normal . u >= mu`` and ``|u| <= a_max`` (|mu| <= a_max).

    By its active set: none (``u_nom``), the row (projection onto the half-space), the
    ball (radial projection) or both (the point of the disc ``normal . u = mu``,
    ``|u| <= a_max`` nearest ``u_nom``: the plane projection clipped to the disc).
    """
    on_plane = u_nom + (mu - float(normal @ u_nom)) * normal
    if float(normal @ u_nom) >= mu:
        cand = u_nom
    else:
        cand = on_plane
    if float(cand @ cand) <= a_max * a_max:
        return cand
    radial = u_nom * (a_max / math.sqrt(float(u_nom @ u_nom)))
    if float(normal @ radial) >= mu:
        return radial
    centre = mu * normal
    off = on_plane - centre
    r = math.sqrt(max(a_max * a_max - mu * mu, 0.0))
    off_norm = math.sqrt(float(off @ off))
    if off_norm > r:
        off = off * (r / off_norm)
    return np.asarray(centre + off)


def solve_rows(u_nom: Array, normals: Array, mu: Array, balls: LimitBalls,
               slack_weight: float | None, hard: int = 0) -> Array | None:
    """``argmin |u - u_nom|^2`` s.t. ``normals @ u >= mu`` and the balls; None if none.

    With ``slack_weight`` the rows may be violated at cost ``slack_weight * s^2`` each,
    except the first ``hard`` rows, kept exactly (feasible when those alone are: the
    balls meet). The answer is inside both balls; rows hold to ~1e-9 (DAQP's primal
    tolerance).
    """
    n, k = u_nom.shape[0], normals.shape[0]
    if slack_weight is None and k:
        if float(mu.max()) > balls.a_max:
            return None                       # one row alone is beyond the ball
        # Exact closed form: the answer of the relaxation with only the most violated row
        # and the acceleration ball, when it is feasible for the whole problem.
        gap = mu - normals @ u_nom
        j = int(np.argmax(gap))
        u1 = one_row(u_nom, normals[j], float(mu[j]), balls.a_max)
        if balls.contains(u1) and bool((normals @ u1 >= mu - _ROW_TOL).all()):
            return u1
    a_max, centre, radius = balls.a_max, balls.centre, balls.radius
    # first cuts: an outer polygon of the acceleration ball, its tangents where the rows
    # push and toward the nominal, the speed ball's tangents along v and the nominal
    dirs = [_DIRECTIONS[n], normals[np.flatnonzero(mu > 0.0)[:8]]]
    offs = [np.full(len(dirs[0]) + len(dirs[1]), a_max)]
    nom = float(np.sqrt(u_nom @ u_nom))
    if nom > a_max:
        dirs.append((u_nom / nom)[None, :])
        offs.append(np.array([a_max]))
    for w in (-centre, u_nom - centre):
        wn = float(np.sqrt(w @ w))
        if wn > 0.0:
            dirs.append((w / wn)[None, :])
            offs.append(np.array([float(w @ centre) / wn + radius]))
    first = np.vstack(dirs)
    nx = n + (k if slack_weight is not None else 0)
    n_fixed = k + first.shape[0]
    a = np.zeros((n_fixed + 2 * _MAX_CUT_ROUNDS, nx))
    a[:k, :n] = -normals
    a[k:n_fixed, :n] = first
    bu = np.ones(nx + a.shape[0])            # unused rows read 0 <= 1
    bl = np.full(nx + a.shape[0], -_INF)
    bu[:nx], bl[:nx] = a_max, -a_max          # simple bounds: the box around the ball
    bu[nx:nx + k] = -mu
    bu[nx + k:nx + n_fixed] = np.concatenate(offs)
    hess = np.eye(nx)
    if slack_weight is not None:
        hess[n:, n:] *= slack_weight
        a[:k, n:] = -np.eye(k)
        bu[n:nx], bl[n:nx] = _INF, 0.0
        bu[n:n + hard] = 0.0                  # the first ``hard`` rows take no slack
    f = np.zeros(nx)
    f[:n] = -u_nom
    sense = np.zeros(len(bu), dtype=np.int32)
    row = nx + n_fixed
    u = u_nom
    for _ in range(_MAX_CUT_ROUNDS):
        x, _, flag, _ = daqp.solve(hess, f, a, bu, bl, sense, primal_tol=1e-9)
        if flag < 1 or not math.isfinite(float(x.sum())):
            return None
        u = np.asarray(x[:n], dtype=np.float64)
        norm_a = math.sqrt(float(u @ u))
        w = u - centre
        norm_v = math.sqrt(float(w @ w))
        if norm_a <= a_max and norm_v <= radius:
            return u
        for norm, g, off in ((norm_a, u, a_max * _SHRINK),
                             (norm_v, w, float(w @ centre) / max(norm_v, 1e-300)
                              + radius * _SHRINK)):
            if norm > (a_max if g is u else radius):
                a[row - nx, :n] = g / norm
                bu[row] = off
                row += 1
    u = balls.into(u)
    if slack_weight is None and np.any(normals @ u < mu - 1e-6 * max(1.0, a_max)):
        return None
    return u


def nearest_first(u_nom: Array, normals: Array, mu: Array, gap: Array, balls: LimitBalls,
                  slack_weight: float) -> Array | None:
    """The fallback's program: the rows in order of their gap (nearest first), the longest
    run of nearest rows that can be kept together kept exactly, the farther ones with slack
    (``slack_weight``), nearest ``u_nom``; None only if the solver fails.

    When no command keeps every row, an equal-weight slack compromise can give up the
    nearest obstacle's row for a far one's, and a far obstacle leaves more ticks to
    recover: nearest first keeps the least time-to-contact rows.
    """
    order = np.argsort(gap, kind="stable")
    normals, mu = normals[order], mu[order]
    keep = 0
    while keep < len(order) and solve_rows(u_nom, normals[:keep + 1], mu[:keep + 1], balls,
                                           None) is not None:
        keep += 1
    return solve_rows(u_nom, normals, mu, balls, slack_weight, keep)


def max_margin(normals: Array, mu: Array, balls: LimitBalls, u_ref: Array) -> tuple[Array, float]:
    """``argmax_u min_j (n_j . u - mu_j)`` within the balls (ties broken toward ``u_ref``):
    the command that keeps every row with the largest common margin, and that margin
    (m/s^2; negative when no command keeps them all). Solved as the QP over ``(u, s)``
    minimising ``s + eps |u - u_ref|^2`` with ``n_j . u + s >= mu_j`` (cuts as above)."""
    n, k = u_ref.shape[0], normals.shape[0]
    a_max, centre, radius = balls.a_max, balls.centre, balls.radius
    dirs = [_DIRECTIONS[n]]
    offs = [np.full(len(dirs[0]), a_max)]
    wn = float(np.sqrt(centre @ centre))
    if wn > 0.0:  # the speed ball's tangent along v
        dirs.append((-centre / wn)[None, :])
        offs.append(np.array([radius - wn]))
    first = np.vstack(dirs)
    nx = n + 1
    n_fixed = k + first.shape[0]
    a = np.zeros((n_fixed + 2 * _MAX_CUT_ROUNDS, nx))
    a[:k, :n] = -normals
    a[:k, n] = -1.0
    a[k:n_fixed, :n] = first
    bu = np.ones(nx + a.shape[0])
    bl = np.full(nx + a.shape[0], -_INF)
    bu[:n], bl[:n] = a_max, -a_max
    bu[n], bl[n] = _INF, -_INF
    bu[nx:nx + k] = -mu
    bu[nx + k:nx + n_fixed] = np.concatenate(offs)
    eps = 1e-3
    hess = np.eye(nx) * eps
    f = np.zeros(nx)
    f[:n] = -eps * u_ref
    f[n] = 1.0
    sense = np.zeros(len(bu), dtype=np.int32)
    row = nx + n_fixed
    u = u_ref
    for _ in range(_MAX_CUT_ROUNDS):
        x, _, flag, _ = daqp.solve(hess, f, a, bu, bl, sense, primal_tol=1e-9)
        if flag < 1 or not math.isfinite(float(x.sum())):
            break
        u = np.asarray(x[:n], dtype=np.float64)
        norm_a = math.sqrt(float(u @ u))
        w = u - centre
        norm_v = math.sqrt(float(w @ w))
        if norm_a <= a_max and norm_v <= radius:
            break
        for norm, g, off in ((norm_a, u, a_max * _SHRINK),
                             (norm_v, w, float(w @ centre) / max(norm_v, 1e-300)
                              + radius * _SHRINK)):
            if norm > (a_max if g is u else radius) and row < len(bu):
                a[row - nx, :n] = g / norm
                bu[row] = off
                row += 1
    u = balls.into(u)
    margin = float(np.min(normals @ u - mu)) if k else math.inf
    return u, margin
