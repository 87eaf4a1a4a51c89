"""The safety filter's barrier and its one-row thresholds (docs/safety.md, section 3).

Pure numpy, vectorised over rows (obstacles and boundary half-spaces). Notation: ``gap``
d (m), ``rate`` = n.(v - v_o) (m/s), ``dist`` = D (m), ``acc_bound`` = A (m/s^2),
``a_brake`` = (1 - control_margin) a_max, ``a_max`` the robot's limit, ``tau`` the
latency (s), ``dt`` = T (s), ``curv`` = c_k (m/s).
"""

from __future__ import annotations

import math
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
               a_brake: Array | float, a_max: Array | float, tau: float, dt: float,
               lam: float) -> Thresholds:
    """The exact single-row thresholds of docs/safety.md (section 3), vectorised.

    Arrays broadcast: ``rate`` may be (2, k) (true and worst-case rates) over (k,) or
    scalar ``gap``, ``dist``, ``acc_bound``, ``curv``, ``a_brake``, ``a_max`` (a
    cooperative pair's rows use the pair's relative limits, :func:`pair_limits`).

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


def pair_limits(coop: Array, acc: Array | float, a_brake: float, a_max: float
                ) -> tuple[Array, Array, Array, Array]:
    """Per obstacle row: ``(A, a_brake, a_max, share)`` for :func:`thresholds`.

    A cooperative row (a fleet vehicle running this filter with the same limits,
    docs/safety.md, 3.8) is the pair's relative row (Wang, Ames & Egerstedt 2017, the
    reciprocal barrier): the relative acceleration ``n.(u_i - u_j)`` is the control, so
    ``A = 0`` and the pair's braking and limit are twice the robot's; each vehicle keeps
    its ``share = 1/2`` of the row (``n.u_i >= mu*/2``; the other, ``n_ji.u_j >= mu*/2``),
    and the two halves add up to the pair's row. Other rows: ``A``, the robot's own
    limits and share 1."""
    coop = np.asarray(coop, dtype=bool)
    return (np.where(coop, 0.0, acc), np.where(coop, 2.0 * a_brake, a_brake),
            np.where(coop, 2.0 * a_max, a_max), np.where(coop, 0.5, 1.0))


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


def scalar_rows(gap: list[float], rate_true: list[float], rate_worst: list[float],
                dist: list[float], acc_bound: list[float], curv: list[float],
                a_brake: float, a_max: float, tau: float, dt: float,
                lam: float, coop: list[bool] | None = None
                ) -> tuple[list[float], list[list[float]]]:
    """:func:`thresholds` for a few rows, in plain floats (no numpy call per operation:
    on 1-6 rows this is several times faster). Returns the true-velocity barriers ``h``
    and the four stages' rows (``BarrierRows.stage``): the stricter of true and worst
    case with decay, the same with invariance, the true rows with decay, with invariance.
    ``coop`` marks the cooperative rows (:func:`pair_limits`: the pair's limits, ``A``
    taken as 0 whatever ``acc_bound`` says, half the row; give them ``rate_worst =
    rate_true``). The same formulas as :func:`thresholds`, :func:`no_dip` and
    :meth:`Thresholds.mu` (a test holds them equal)."""
    b = 0.5 * dt * dt + dt * tau
    beta = dt / b
    h_out: list[float] = []
    stages: list[list[float]] = [[], [], [], []]
    flags = coop if coop is not None else [False] * len(gap)
    for d, r_t, r_w, dd, acc_j, ck, pair in zip(gap, rate_true, rate_worst, dist, acc_bound,
                                                curv, flags, strict=True):
        acc, a_b, a_m, share = ((0.0, 2.0 * a_brake, 2.0 * a_max, 0.5) if pair
                                else (acc_j, a_brake, a_max, 1.0))
        a2 = 2.0 * (a_b - acc)
        root = math.sqrt(a2)
        a_tot = a_m + acc
        c1, c2 = 0.5 * tau * tau * a_tot, tau * a_tot
        s = d - dd
        shift = (0.5 * dt * dt + tau * dt) * acc + ck * tau
        per: list[tuple[float, float]] = []
        for r in (r_t, r_w):
            s_now = s + r * tau - c1
            h = math.copysign(math.sqrt(a2 * abs(s_now)), s_now) + r - c2
            s0 = s_now + r * dt - shift
            c0 = r - acc * dt - ck - c2
            if s > 0.0:
                ahead = -r * dt
                dip = acc + (r * r / (2.0 * s) if ahead > 2.0 * s
                             else 2.0 * (ahead - s) / (dt * dt))
            else:
                dip = -math.inf
            out = []
            for target in ((1.0 - lam) * h, min((1.0 - lam) * h, 0.0)):
                k = target - c0 + beta * s0
                ak = abs(k)
                z = 2.0 * ak / (root + math.sqrt(root * root + 4.0 * beta * ak))
                out.append(share * max((math.copysign(z * z, k) - s0) / b, dip))
            per += [(h, out[0]), (h, out[1])]
        (h_t, dec_t), (_, inv_t), (_, dec_w), (_, inv_w) = per
        h_out.append(h_t)
        stages[0].append(max(dec_t, dec_w))
        stages[1].append(max(inv_t, inv_w))
        stages[2].append(dec_t)
        stages[3].append(inv_t)
    return h_out, stages


def screen_distance(speed_bound: float, dist_max: float, acc_max: float, a_brake: float,
                    a_max: float, r_rob: float, tau: float, dt: float, lam: float) -> float:
    """A gap beyond which an obstacle's rows cannot bind this tick (docs/safety.md, 4).

    For every obstacle with ``gap > screen_distance``, closing at most at
    ``speed_bound`` (``|v| + |v_o|`` bounds ``-rate`` in both layers), with ``D <=
    dist_max`` and ``A <= acc_max``: even ``mu = -a_max`` (full acceleration toward it)
    keeps ``H' >= (1 - lambda) H`` (so invariance too) and the gap above ``D`` within the
    tick, so its rows have ``mu* <= -a_max`` and never enter a QP. With ``w`` the speed
    bound, ``s_lo = d - w tau - c1 - D`` (the least latency-shifted gap), ``Ds = w T +
    (T^2/2 + tau T)(a_max + A) + c_k tau`` and ``dr = (a_max + A) T + c_k`` (the most the
    gap and the rate can lose in the tick), concavity of ``phi`` gives
    ``H'_low - (1 - lambda) H >= lambda sqrt(2a' X) - lambda (w + c2) - dr - Ds sqrt(a' / (2X))``
    with ``X = s_lo - Ds``, non-negative once ``sqrt(X) >= y``, the positive root of
    ``lambda sqrt(2a') y^2 - K y - a' Ds / sqrt(2a') = 0``, ``K = lambda (w + c2) + dr``.
    ``c_k`` is bounded at the screen computed without it (it falls with the gap).
    """
    a_tot = a_max + acc_max
    a_prime = a_brake - acc_max
    c1, c2 = 0.5 * tau * tau * a_tot, tau * a_tot
    root2a = math.sqrt(2.0 * a_prime)
    no_dip_gap = dist_max + speed_bound * dt + 0.5 * a_tot * dt * dt

    def screen(c_k: float) -> float:
        ds = speed_bound * dt + (0.5 * dt * dt + tau * dt) * a_tot + c_k * tau
        k = lam * (speed_bound + c2) + a_tot * dt + c_k
        y = (k + math.sqrt(k * k + 4.0 * lam * a_prime * ds)) / (2.0 * lam * root2a)
        return max(dist_max + c1 + speed_bound * tau + ds + y * y, no_dip_gap)

    first = screen(0.0)
    centre = max(first + r_rob - 0.5 * a_tot * dt * dt, EPS_DIST_M)
    return screen(a_tot * a_tot * dt ** 3 / (8.0 * centre))   # c_k at the first screen


@dataclass(frozen=True, slots=True)
class BarrierRows:
    """All rows of one tick: obstacles first, then boundaries.

    ``normals`` (k, n); ``h`` (k,) the true-velocity barrier of every row now (m/s);
    ``stages`` (4, k): each QP stage's rows, strictest first (:meth:`stage`);
    ``obstacles``: how many of the k rows are obstacles; ``names``: the boundary rows'
    names; ``index``: the input index of each obstacle row (the filter leaves out
    obstacles that cannot bind, :func:`screen_distance`; None: every obstacle, in order);
    ``both``: the vectorised :class:`Thresholds` they came from (layer 0 with the
    estimated obstacle velocities, "true"; layer 1 with each obstacle turned straight at
    the robot at its current speed, ``rate = n.v - |v_o|``, "worst case"), or None when
    they were computed row by row (:func:`scalar_rows`); ``gap`` (k,) each row's gap
    ``d`` (m; the fallback keeps the nearest rows first), None when not given (then the
    fallback orders them by ``h``).
    """

    normals: Array
    h: Array
    stages: Array
    obstacles: int
    names: tuple[str, ...]
    index: Array | None = None
    both: Thresholds | None = None
    gap: Array | None = None

    @classmethod
    def of(cls, normals: Array, both: Thresholds, obstacles: int, names: tuple[str, ...],
           index: Array | None = None, share: Array | float = 1.0,
           gap: Array | None = None) -> BarrierRows:
        """From vectorised thresholds (rates of shape (2, k)); ``share`` (k,) scales each
        row (1/2 for a cooperative pair's, :func:`pair_limits`)."""
        dec, inv = share * both.decay(), share * both.invariant()
        stages = np.stack([np.maximum(dec[0], dec[1]), np.maximum(inv[0], inv[1]),
                           dec[0], inv[0]])
        return cls(normals, np.asarray(both.h[0]), stages, obstacles, names, index, both,
                   None if gap is None else np.asarray(gap, dtype=np.float64))

    def obstacle_index(self, row: int) -> int:
        """The input index of obstacle row ``row``."""
        return row if self.index is None else int(self.index[row])

    def first(self) -> Array:
        """The first stage's rows: the stricter of true and worst-case, with decay."""
        return np.asarray(self.stages[0])

    def invariant_true(self) -> Array:
        """True-velocity rows for invariance only (the last stage and the fallback's)."""
        return np.asarray(self.stages[3])

    def stage(self, i: int) -> Array:
        """The rows of QP stage ``i`` (names in ``STAGE_NAMES``), strictest first: the
        stricter of true and worst case with decay, then with invariance; the true rows
        with decay, then with invariance (each stage's rows only relax the one before)."""
        return np.asarray(self.stages[i])
