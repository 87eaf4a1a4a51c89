"""The repulsion's force total on plain floats, for a few repulsing rows (issue 13).

With a handful of repulsing obstacles numpy's per-call cost dominates the implicit solve's
force checks, so :func:`few_rows_total` runs the very operations of
:func:`apf_mav.core.repulsion.repulsion_terms`, in the same order, on Python floats (IEEE
doubles, as numpy's element-wise operations). The two sums whose order is numpy's own
choice are written in that order: a row's dot product as numpy's einsum kernel adds it
(even and odd terms apart), a row's norm as ``norm_rows`` does; :func:`_same_floats_as_numpy`
checks both on this machine when the module loads, and if they differ the float path is
off (``FEW_ROWS`` rows or fewer are then numpy's too). The results are bit-identical to
numpy's (``tests/unit/test_repulsion_floats.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.numerics import MAX_RELATIVE, norm_rows

Array = NDArray[np.float64]


#: Up to this many repulsing obstacles, :func:`few_rows_total` runs on plain floats.
FEW_ROWS = 8


@dataclass(frozen=True, slots=True)
class FewRows:
    """The repulsing rows of a :class:`~apf_mav.core.repulsion.RepulsionPrep` as plain
    floats (few of them: numpy's per-call cost would dominate), in row order."""

    e_ro: list[list[float]]
    e_or: list[list[float]]
    a_obs: list[list[float]]
    s: list[float]
    rho_c: list[float]
    f_q12: list[list[float]]
    f_v: list[list[float]]
    ds: list[float]
    bracket0: list[float]
    u: list[list[float]]


def few_rows(active: NDArray[np.bool_], e_ro: Array, e_or: Array, a_obs: Array, s: Array,
              rho_c: Array, f_q12: Array, f_v: Array, ds: Array, bracket0: Array,
              u: Array) -> FewRows | None:
    idx = np.flatnonzero(active)
    if idx.size > FEW_ROWS or not _FLOATS_OK or e_ro.shape[1] not in (2, 3):
        return None
    return FewRows(e_ro[idx].tolist(), e_or[idx].tolist(), a_obs[idx].tolist(),
                    s[idx].tolist(), rho_c[idx].tolist(), f_q12[idx].tolist(),
                    f_v[idx].tolist(), ds[idx].tolist(), bracket0[idx].tolist(),
                    u[idx].tolist())


def few_rows_total(few: FewRows, aa: list[float], w_a: float, eta_3: float,
                   max_force: float, smooth_v: bool) -> list[float] | None:
    """Eq. (30) superposed over the repulsing rows at robot acceleration ``aa`` (n floats),
    the operations of :func:`~apf_mav.core.repulsion.repulsion_terms` in their order; None
    when a relative acceleration must be clipped (numpy's path handles that)."""
    n = len(aa)
    eta_3_capped = min(eta_3, max_force)
    total = [0.0] * n
    for k, e in enumerate(few.e_ro):
        da = [x - y for x, y in zip(aa, few.a_obs[k], strict=True)]
        if math.hypot(*da) > MAX_RELATIVE:
            return None  # the clipped case: numpy's own path
        a_ro = _dot(da, e)                                              # (21)
        a_perp = [x - a_ro * y for x, y in zip(da, e, strict=True)]    # (27)
        if w_a == 0.0:
            g, dg = (a_ro, 1.0) if a_ro > 0.0 else (0.0, 0.0)
        else:
            t = min(max(a_ro / w_a, 0.0), 1.0)
            g, dg = (a_ro - 0.5 * w_a if a_ro >= w_a else 0.5 * w_a * t * t), t
        wk = few.s[k] * dg
        apn = _norm_floats(a_perp)
        # (31) F_rep_q3 = eta_3 a_ro_perp e_ro_perp / ||q - q_obs||, capped
        mag = min(eta_3 * apn / few.rho_c[k], max_force)
        unit = [x / apn for x in a_perp] if apn > 0.0 else [0.0] * n
        f_q12, f_v, e_or = few.f_q12[k], few.f_v[k], few.e_or[k]
        row = [((f_q12[i] + wk * (mag * unit[i])) + f_v[i]) + wk * (eta_3_capped * e_or[i])
               for i in range(n)]                                       # (30)
        if smooth_v:
            u = few.u[k]
            un = _norm_floats(u)
            m_sw = min(few.ds[k] * (few.bracket0[k] + eta_3 * g) * un, max_force)
            row = [r + m_sw * (x / un if un > 0.0 else 0.0) for r, x in zip(row, u,
                                                                            strict=True)]
        total = [t0 + r for t0, r in zip(total, row, strict=True)]
    return total


def _dot(x: list[float], y: list[float]) -> float:
    """``np.einsum("ij,ij->i")`` of one row of 2 or 3, in the order numpy adds them (its
    kernel keeps even and odd terms apart: ``(x0 y0 + x2 y2) + x1 y1``)."""
    if len(x) == 2:
        return x[0] * y[0] + x[1] * y[1]
    return (x[0] * y[0] + x[2] * y[2]) + x[1] * y[1]


def _same_floats_as_numpy() -> bool:
    """True if :func:`_dot` and :func:`_norm_floats` give numpy's floats on this machine
    (the order of numpy's sums is its kernels' choice; if it differs, the float path is
    off and :func:`repulsion_total` always runs numpy's)."""
    rng = np.random.default_rng(12345)
    for n in (2, 3):
        x, y = rng.normal(size=(64, n)), rng.normal(size=(64, n))
        dots = np.einsum("ij,ij->i", x, y).tolist()
        norms = norm_rows(x).tolist()
        for k in range(64):
            if (_dot(x[k].tolist(), y[k].tolist()) != dots[k]
                    or _norm_floats(x[k].tolist()) != norms[k]):
                return False
    return True


def _norm_floats(x: list[float]) -> float:
    """:func:`apf_mav.core.numerics.norm_rows` of one row, the same operations."""
    scale = max(abs(v) for v in x)
    safe = scale if scale > 0.0 else 1.0
    sq = 0.0
    for v in x:
        u = v / safe
        sq += u * u
    return scale * math.sqrt(sq)


_FLOATS_OK = _same_floats_as_numpy()


