"""The safety filter's barrier and its one-row thresholds (docs/safety.md, section 3).

Pure numpy, vectorised over rows (obstacles and boundary half-spaces). Notation: ``gap``
d (m), ``rate`` = n.(v - v_o) (m/s), ``dist`` = D (m), ``acc_bound`` = A (m/s^2),
``a_brake`` = (1 - control_margin) a_max, ``a_max`` the robot's limit, ``tau`` the
latency (s), ``dt`` = T (s), ``curv`` = c_k (m/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray
#: Floor of the robot-centre-to-obstacle distance in the curvature bound, m.
EPS_DIST_M = 1e-3
#: The QP stages in order (BarrierRows.stage): strictest first.
STAGE_NAMES = ("worst_case", "worst_case", "true_velocity", "true_velocity")


def signed_root(s: Array, a_prime: Array) -> Array:
    """phi(s) = sign(s) sqrt(2 a' |s|): the closing speed a braking at a' can cancel in s."""
    return np.asarray(np.sign(s) * np.sqrt(2.0 * a_prime * np.abs(s)))


def braking_barrier(gap: Array, rate: Array, dist: Array, acc_bound: Array, a_brake: float,
                    a_max: float, tau: float) -> Array:
    """H = phi(d + rate tau - c1 - D) + rate - c2, the latency-aware braking barrier (m/s).

    ``c1 = (a_max + A) tau^2 / 2`` and ``c2 = (a_max + A) tau`` are the gap and closing
    speed the pair can lose during the latency whatever the robot does within ``a_max``;
    ``a' = a_brake - A``. H >= 0 means: braking at a' from when the command takes effect
    stops the closing before the gap falls to D. H is increasing in gap and rate.
    """
    acc_bound = np.asarray(acc_bound, dtype=np.float64)
    a_tot = a_max + acc_bound
    s = gap + rate * tau - 0.5 * a_tot * tau * tau - dist
    return np.asarray(signed_root(s, a_brake - acc_bound) + rate - a_tot * tau)


def curvature_term(gap: Array, acc_bound: Array | float, r_rob: float, a_max: float,
                   dt: float) -> Array:
    """c_k = (a_max + A)^2 T^3 / (8 (d + R_rob - |delta|)), |delta| = (a_max + A) T^2 / 2.

    The most the rate can lose in one tick to the rotation of the normal (the signed
    distance of a convex set has Hessian <= 1 / distance), m/s.
    """
    a_tot = a_max + acc_bound
    centre = np.maximum(gap + r_rob - 0.5 * a_tot * dt * dt, EPS_DIST_M)
    return np.asarray(a_tot * a_tot * dt ** 3 / (8.0 * centre))


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Per row: the barrier ``h`` now, the decay target ``(1 - lambda) h`` and the
    constants of the one-tick bound; :meth:`mu` gives the row for any target."""

    h: Array
    target: Array
    s0: Array
    c0: Array
    root: Array
    dip: Array
    b: float
    beta: float

    def mu(self, target: Array, layer: int | slice = slice(None)) -> Array:
        """The least ``n.u`` with ``H' >= target`` and no dip below D within the tick
        (per row; ``layer`` picks the first axis when the rates were stacked)."""
        s0, root = self.s0[layer], self.root
        k = target - self.c0[layer] + self.beta * s0
        ak = np.abs(k)
        z = 2.0 * ak / (root + np.sqrt(root * root + 4.0 * self.beta * ak))
        return np.maximum((np.sign(k) * z * z - s0) / self.b, self.dip[layer])

    def decay(self) -> Array:
        """Rows for ``H' >= (1 - lambda) H``."""
        return self.mu(self.target)

    def invariant(self) -> Array:
        """Rows for ``H' >= min(0, (1 - lambda) H)`` (plain invariance when H >= 0)."""
        return self.mu(np.minimum(self.target, 0.0))


def thresholds(gap: Array, rate: Array, dist: Array | float, acc_bound: Array | float,
               curv: Array,
               a_brake: float, a_max: float, tau: float, dt: float,
               lam: float) -> Thresholds:
    """The exact single-row thresholds of docs/safety.md (section 3), vectorised.

    Arrays broadcast: ``rate`` may be (2, k) (true and worst-case rates) over (k,) or
    scalar ``gap``, ``dist``, ``acc_bound``, ``curv``.

    One tick of a held ``u`` (``mu = n.u``) and any obstacle with ``|a_o| <= A``::

        d'    >= d + rate T + (mu - A) T^2 / 2
        rate' >= rate + (mu - A) T - c_k
        H'    >= phi(S0 + B mu) + C0 + T mu
        S0 = d + rate (T + tau) - A T^2 / 2 - A tau T - c_k tau - c1 - D,  B = T^2/2 + T tau
        C0 = rate - A T - c_k - c2

    ``phi(s) + beta s`` (``beta = T / B``) is odd and increasing, so ``H' >= target`` iff
    ``mu >= (s* - S0) / B`` where ``phi(s*) + beta s* = K = target - C0 + beta S0``:
    ``s* = sign(K) z^2``, ``z = 2 |K| / (sqrt(2a') + sqrt(2a' + 4 beta |K|))``.
    """
    a_prime2 = 2.0 * (a_brake - acc_bound)
    a_tot = a_max + acc_bound
    c1, c2 = 0.5 * tau * tau * a_tot, tau * a_tot
    s_now = gap + rate * tau - c1 - dist
    h = np.sign(s_now) * np.sqrt(a_prime2 * np.abs(s_now)) + rate - c2
    s0 = (s_now + rate * dt - (0.5 * dt * dt + tau * dt) * acc_bound - curv * tau)
    c0 = rate - acc_bound * dt - curv - c2
    b = 0.5 * dt * dt + dt * tau
    return Thresholds(h=h, target=(1.0 - lam) * h, s0=s0, c0=c0,
                      root=np.asarray(np.sqrt(a_prime2)), dip=no_dip(gap - dist, rate,
                                                                     acc_bound, dt),
                      b=b, beta=dt / b)


def no_dip(s: Array, rate: Array, acc_bound: Array | float, dt: float) -> Array:
    """The least ``n.u`` keeping the gap's lower bound ``s + rate t + (mu - A) t^2 / 2``
    >= 0 for all t in [0, T] (docs/safety.md, 3.6): the ticks alone could step over a dip.

    With ``s > 0``: ``mu - A = rate^2 / (2 s)`` when the stop falls within the tick
    (``-rate T > 2 s``), else ``-2 (s + rate T) / T^2`` (the tick's end; exact for an
    opening rate too); no constraint (``-inf``) when already inside D (``s <= 0``: H
    decides).
    """
    ahead = -rate * dt
    need = np.where(ahead > 2.0 * s, rate * rate / (2.0 * np.maximum(s, 1e-300)),
                    2.0 * (ahead - s) / (dt * dt))
    return np.asarray(np.where(s > 0.0, acc_bound + need, -np.inf))


@dataclass(frozen=True, slots=True)
class BarrierRows:
    """All rows of one tick: obstacles first (input order), then boundaries.

    ``normals`` (k, n); ``both``: the thresholds with rates of shape (2, k): layer 0 with
    the estimated obstacle velocities ("true"), layer 1 with each obstacle turned
    straight at the robot at its current speed (``rate = n.v - |v_o|``, "worst case");
    ``decay`` (2, k) their decay rows; ``obstacles``: how many of the k rows are
    obstacles; ``names``: the boundary rows' names. :meth:`stages` lists the QP stages.
    """

    normals: Array
    both: Thresholds
    decay: Array
    obstacles: int
    names: tuple[str, ...]

    @property
    def h(self) -> Array:
        """The true-velocity barrier of every row now (m/s)."""
        return np.asarray(self.both.h[0])

    def first(self) -> Array:
        """The first stage's rows: the stricter of true and worst-case, with decay."""
        return np.maximum(self.decay[0], self.decay[1])

    def invariant_true(self) -> Array:
        """True-velocity rows for invariance only (the last stage and the fallback's)."""
        return self.both.mu(np.minimum(self.both.target[0], 0.0), 0)

    def stage(self, i: int) -> Array:
        """The rows of QP stage ``i`` (names in ``STAGE_NAMES``), strictest first: the
        stricter of true and worst case with decay, then with invariance; the true rows
        with decay, then with invariance (each stage's rows only relax the one before)."""
        if i == 0:
            return self.first()
        if i == 2:
            return np.asarray(self.decay[0])
        if i == 3:
            return self.invariant_true()
        inv = self.both.invariant()
        return np.maximum(inv[0], inv[1])
