"""The repulsion's linearisations in the robot acceleration ``a``, for the implicit solve.

Split from :mod:`apf_mav.core.repulsion` (whose docstring has the equations):
:func:`repulsion_affine` gives ``F_rep(a) = c + J a`` with every active obstacle's case
ramp held on or off, :func:`repulsion_jacobian` the exact ``dF_rep / da`` at one ``a``.
Both take the ``a``-independent half, :class:`~apf_mav.core.repulsion.RepulsionPrep`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.numerics import relative
from apf_mav.core.repulsion import RepulsionPrep, case_ramp

Array = NDArray[np.float64]


def repulsion_affine(prep: RepulsionPrep, on: NDArray[np.bool_]) -> tuple[Array, Array]:
    """``(J, c)`` with ``F_rep(a) = c + J a``, each active obstacle held ``on`` (``a_ro >=
    w_a``: ``g' = 1``, ``g = a_ro - w_a/2``) or off (``a_ro <= 0``: ``g = g' = 0``), caps not
    reached (the caller checks both through the residual). (31): F_rep_q3 = s eta_3 P
    (a - a_obs) / rho, ``P = I - e_ro e_ro^T``; (33): s eta_3 e_or; F_rep_sw: ``s' eta_3 g u``."""
    p = prep.p
    n = prep.e_ro.shape[1]
    rows = prep.f_q12 + prep.f_v
    if prep.f_sw0 is not None:
        rows = rows + prep.f_sw0
    c = rows.sum(axis=0)
    jac = np.zeros((n, n))
    idx = np.flatnonzero(on & prep.active)
    if idx.size == 0:
        return jac, c
    e, a_obs, u = prep.e_ro[idx], prep.a_obs[idx], prep.u[idx]
    k = prep.s[idx] * p.eta_3 / prep.rho_c[idx]
    proj = np.eye(n)[None, :, :] - e[:, :, None] * e[:, None, :]
    jac += np.einsum("i,ijk->jk", k, proj)
    c = c - np.einsum("i,ijk,ik->j", k, proj, a_obs)
    c = c + min(p.eta_3, p.max_force) * (prep.s[idx] @ prep.e_or[idx])
    if prep.f_sw0 is not None:
        ks = prep.ds[idx] * p.eta_3
        jac += np.einsum("i,ij,ik->jk", ks, u, e)
        off = np.einsum("ij,ij->i", e, a_obs) + 0.5 * p.switch_width_a_m_s2
        c = c - (ks * off) @ u
    return jac, c


def repulsion_jacobian(prep: RepulsionPrep, a: Array) -> Array:
    """``dF_rep / da`` (n, n) at ``a`` (caps ignored): for each obstacle
    ``s g' eta_3 P / rho + s g'' (eta_3 a_perp / rho + eta_3 e_or) e_ro^T
    + s' eta_3 g' u e_ro^T``."""
    p = prep.p
    n = prep.e_ro.shape[1]
    da = relative(a[None, :], prep.a_obs)
    a_ro = np.einsum("ij,ij->i", da, prep.e_ro)
    a_perp = da - a_ro[:, None] * prep.e_ro
    _, dg, ddg = case_ramp(a_ro, p.switch_width_a_m_s2)
    e = prep.e_ro
    k = prep.s * dg * p.eta_3 / prep.rho_c
    proj = np.eye(n)[None, :, :] - e[:, :, None] * e[:, None, :]
    jac = np.einsum("i,ijk->jk", k, proj)
    bend = (prep.s * ddg)[:, None] * (p.eta_3 * a_perp / prep.rho_c[:, None]
                                      + p.eta_3 * prep.e_or)
    jac += np.einsum("ij,ik->jk", bend, e)
    if prep.f_sw0 is not None:
        jac += np.einsum("i,ij,ik->jk", prep.ds * p.eta_3 * dg, prep.u, e)
    return jac
