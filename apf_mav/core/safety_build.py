"""The safety filter's rows for one tick: every obstacle's and boundary's ``n . u >= mu``.

:class:`RowBuilder` turns the tick's inputs (robot state, each obstacle's gap, normal,
velocity, acceleration and sigma) into :class:`~apf_mav.core.safety_rows.BarrierRows`:

1. the screen: obstacles farther than :func:`~apf_mav.core.safety_rows.screen_distance`
   cannot bind this tick (proof in its docstring and docs/safety.md, section 4) and are
   left out, so far obstacles cost one vector comparison;
2. a few rows (up to :data:`SCALAR_ROWS`) in plain floats
   (:func:`~apf_mav.core.safety_rows.scalar_rows`), more vectorised
   (:func:`~apf_mav.core.safety_rows.thresholds`): the same formulas.

Boundaries (a convex geofence, an altitude floor and ceiling) are half-spaces
``a . x <= b`` of the robot's centre, built once.
"""

from __future__ import annotations

import math

import numpy as np

from apf_mav.core.geometry import validate_polygon
from apf_mav.core.safety_config import SafetyConfig
from apf_mav.core.safety_rows import (
    EPS_DIST_M,
    BarrierRows,
    curvature_term,
    pair_limits,
    scalar_rows,
    screen_distance,
    thresholds,
)

Array = np.ndarray
#: Up to this many rows (obstacles that may bind, plus boundaries) are computed in plain
#: floats (``scalar_rows``), above it vectorised (``thresholds``).
SCALAR_ROWS = 6
#: Up to this many obstacles are screened in plain floats, above it vectorised.
SCREEN_IN_FLOATS = 48


class RowBuilder:
    """The rows of a filter with ``config`` in ``ndim`` dimensions, for a robot with
    acceleration limit ``a_max``, braking ``brake = (1 - control_margin) a_max`` and
    radius ``r_rob``."""

    def __init__(self, config: SafetyConfig, ndim: int, a_max: float, brake: float,
                 r_rob: float) -> None:
        self.config, self.ndim = config, ndim
        self.a_max, self.brake, self.r_rob = a_max, brake, r_rob
        self.bnd_a, self.bnd_b, self.names = self._boundaries()

    def _boundaries(self) -> tuple[Array, Array, tuple[str, ...]]:
        """Half-spaces ``a . x <= b`` (unit ``a``) the robot's centre must keep inside."""
        c, n = self.config, self.ndim
        rows: list[Array] = []
        offs: list[float] = []
        names: list[str] = []
        if c.geofence:
            verts = validate_polygon(c.geofence)
            area2 = float(np.sum(verts[:, 0] * np.roll(verts[:, 1], -1)
                                 - np.roll(verts[:, 0], -1) * verts[:, 1]))
            for i, (p, q) in enumerate(zip(verts, np.roll(verts, -1, axis=0), strict=True)):
                e = q - p
                out = math.copysign(1.0, area2) * np.array([e[1], -e[0]]) / np.linalg.norm(e)
                a = np.zeros(n)
                a[:2] = out
                rows.append(a)
                offs.append(float(out @ p))
                names.append(f"geofence[{i}]")
        if c.altitude_floor_m is not None:      # altitude -z >= floor  <=>  z <= -floor
            rows.append(np.eye(n)[2])
            offs.append(-c.altitude_floor_m)
            names.append("altitude_floor")
        if c.altitude_ceiling_m is not None:    # -z <= ceiling
            rows.append(-np.eye(n)[2])
            offs.append(c.altitude_ceiling_m)
            names.append("altitude_ceiling")
        return np.array(rows).reshape(-1, n), np.array(offs), tuple(names)

    def rows(self, p: Array, v: Array, dt: float, d: Array, nrm: Array, vo: Array,
             ao: Array | None, sig: Array | None, screen: bool = False,
             coop: Array | None = None) -> BarrierRows:
        """The tick's rows; ``coop`` (m,) bool marks the cooperative obstacles (fleet
        vehicles running this filter: the pair's reciprocal row, no worst case;
        :func:`~apf_mav.core.safety_rows.pair_limits`)."""
        c, a_max = self.config, self.a_max
        a_o = c.obstacle_accel_bound_m_s2
        lam = min(1.0, c.gain_1_s * dt)
        index = None
        m = d.shape[0]
        if coop is not None and not coop.any():
            coop = None
        if screen and m > 1:  # leave out the obstacles whose rows cannot bind
            sel = self._screen(v, dt, d, vo, ao, sig, lam, coop is not None)
            if len(sel) < m:
                index = np.array(sel)
                d, nrm, vo = d[index], nrm[index], vo[index]
                ao = None if ao is None else ao[index]
                sig = None if sig is None else sig[index]
                coop = None if coop is None else coop[index]
        if screen and d.shape[0] + len(self.names) <= SCALAR_ROWS:
            return self._scalar(p, v, dt, d, nrm, vo, ao, sig, lam, index, coop)
        acc: Array | float = a_o
        if ao is not None:  # an estimate above A_o tightens that row, up to halfway to a' = 0
            acc = np.clip(np.sqrt(np.einsum("ij,ij->i", ao, ao)), a_o, 0.5 * (a_o + self.brake))
        dist: Array | float = c.margin_m if sig is None else c.margin_m + c.k_sigma * sig
        nv = nrm @ v
        rates = [nv - np.einsum("ij,ij->i", nrm, vo), nv - np.sqrt(np.einsum("ij,ij->i", vo, vo))]
        brake: Array | float = self.brake
        lim: Array | float = a_max
        share: Array | float = 1.0
        if coop is not None:  # the pair's reciprocal rows: no worst case, half each
            rates[1] = np.where(coop, rates[0], rates[1])
            acc, brake, lim, share = pair_limits(coop, acc, self.brake, a_max)
        curv = curvature_term(d, np.asarray(lim) - a_max + acc, self.r_rob, a_max, dt)
        normals, gap = nrm, d
        if self.names:  # boundaries: gap to the robot's surface along -a; static, flat
            m, nb = d.shape[0], len(self.names)
            normals = np.vstack([nrm, -self.bnd_a])
            gap = np.concatenate([d, self.bnd_b - self.bnd_a @ p - self.r_rob])
            rate_b = -self.bnd_a @ v
            rates = [np.concatenate([r, rate_b]) for r in rates]
            acc = np.concatenate([np.broadcast_to(acc, (m,)), np.zeros(nb)])
            curv = np.concatenate([curv, np.zeros(nb)])
            dist = np.concatenate([np.broadcast_to(dist, (m,)), np.full(nb, c.margin_m)])
            if coop is not None:
                brake = np.concatenate([brake, np.full(nb, self.brake)])
                lim = np.concatenate([lim, np.full(nb, a_max)])
                share = np.concatenate([share, np.ones(nb)])
        both = thresholds(gap, np.array(rates), dist, acc, curv, brake, lim,
                          c.latency_s, dt, lam)
        return BarrierRows.of(normals, both, nrm.shape[0], self.names, index, share, gap)

    def _screen(self, v: Array, dt: float, d: Array, vo: Array, ao: Array | None,
                sig: Array | None, lam: float, coop: bool = False) -> list[int]:
        """The obstacles within :func:`screen_distance` (the nearest at least, so that
        ``min_barrier`` reports it), input order; plain floats for a few obstacles.
        With cooperative rows (``coop``) the screen is the farther of the robot's and the
        pair's (A = 0, twice the limits: half a pair's row is below -a_max when the
        pair's row is below -2 a_max)."""
        c = self.config
        m = d.shape[0]
        small = m <= SCREEN_IN_FLOATS
        speed2 = ([sum(x * x for x in row) for row in vo.tolist()] if small
                  else np.einsum("ij,ij->i", vo, vo))
        a_o = c.obstacle_accel_bound_m_s2
        speed = math.sqrt(float(v @ v)) + math.sqrt(float(max(speed2)))
        dist_max = c.margin_m + (0.0 if sig is None else c.k_sigma * float(sig.max()))
        far = screen_distance(speed, dist_max, a_o if ao is None else 0.5 * (a_o + self.brake),
                              self.brake, self.a_max, self.r_rob, c.latency_s, dt, lam)
        if coop:
            far = max(far, screen_distance(speed, dist_max, 0.0, 2.0 * self.brake,
                                           2.0 * self.a_max, self.r_rob, c.latency_s, dt,
                                           lam))
        if small:
            dl = d.tolist()
            sel = [j for j in range(m) if dl[j] <= far]
            return sel or [min(range(m), key=dl.__getitem__)]
        idx = np.flatnonzero(d <= far)
        return idx.tolist() if idx.shape[0] else [int(d.argmin())]

    def _scalar(self, p: Array, v: Array, dt: float, d: Array, nrm: Array, vo: Array,
                ao: Array | None, sig: Array | None, lam: float,
                index: Array | None, coop: Array | None = None) -> BarrierRows:
        """:meth:`_rows` for a few rows, in plain floats (``scalar_rows``)."""
        c, a_max, r_rob = self.config, self.a_max, self.r_rob
        a_o, cap = c.obstacle_accel_bound_m_s2, 0.5 * (c.obstacle_accel_bound_m_s2 + self.brake)
        vl = v.tolist()
        gap, r_t, r_w, dist, acc, curv = d.tolist(), [], [], [], [], []
        aol = ao.tolist() if ao is not None else None
        sgl = sig.tolist() if sig is not None else None
        pairs: list[bool] = [False] * len(gap) if coop is None else coop.tolist()
        for j, (nj, oj) in enumerate(zip(nrm.tolist(), vo.tolist(), strict=True)):
            nv = sum(a * b for a, b in zip(nj, vl, strict=True))
            r_t.append(nv - sum(a * b for a, b in zip(nj, oj, strict=True)))
            # a cooperative pair's row has no worst case (pair_limits)
            r_w.append(r_t[-1] if pairs[j] else nv - math.sqrt(sum(a * a for a in oj)))
            a_j = a_o if aol is None else min(max(math.sqrt(sum(x * x for x in aol[j])), a_o),
                                              cap)
            acc.append(a_j)
            dist.append(c.margin_m if sgl is None else c.margin_m + c.k_sigma * sgl[j])
            a_tot = 2.0 * a_max if pairs[j] else a_max + a_j
            centre = max(gap[j] + r_rob - 0.5 * a_tot * dt * dt, EPS_DIST_M)
            curv.append(a_tot * a_tot * dt ** 3 / (8.0 * centre))
        normals = nrm
        if self.names:  # boundaries: gap to the robot's surface along -a; static, flat
            normals = np.vstack([nrm, -self.bnd_a])
            gb = (self.bnd_b - self.bnd_a @ p - r_rob).tolist()
            rb = (-self.bnd_a @ v).tolist()
            nb = len(gb)
            gap += gb
            r_t += rb
            r_w += rb
            dist += [c.margin_m] * nb
            acc += [0.0] * nb
            curv += [0.0] * nb
            pairs += [False] * nb
        h, stages = scalar_rows(gap, r_t, r_w, dist, acc, curv, self.brake, a_max,
                                c.latency_s, dt, lam, pairs if coop is not None else None)
        return BarrierRows(normals, np.array(h), np.array(stages).reshape(4, len(gap)),
                           nrm.shape[0], self.names, index, gap=np.array(gap))

