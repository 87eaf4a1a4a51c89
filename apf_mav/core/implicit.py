"""The Yin field as a function of the robot acceleration, and the implicit ``m a = F(a)``.

:class:`YinField` holds one tick's field with everything that does not depend on ``a``
evaluated once (the attraction's (16)-(17), the repulsion's prepared half); ``force(a)``
adds the ``a``-dependent terms, (18) and (31) F_rep_q3, (33), which are cheap.

:func:`solve` finds ``a`` with ``m a = F(a)`` (the implicit scheme of the planner):

1. no repulsion active: F depends on ``a`` through (18) alone; exact closed form for any k
   (:func:`attraction_only_acc`);
2. ``k = 2``: F is affine in ``a`` while each active obstacle stays on one side of (19)'s
   case switch at ``a_ro = 0`` (with the smooth switch: in one of the ramp's flat parts),
   ``F(a) = c + J a``: one linear solve ``(m I - J) a = c`` (:func:`affine_balance`), the
   cases taken at the warm start (the previous tick's acceleration), then, if the solution
   lies in other cases, once more with those;
3. ``k != 2``: the closed form of 1 with every active obstacle held in case 2 (``a_ro <=
   0``, no ``a``-dependent repulsion);
4. otherwise (the case changes within the solve, or the ramp of the smooth switch):
   Newton's method from the warm start, with a dogleg trust region
   (:func:`newton_balance`).

With ``[planner.goal_scaling]`` the repulsion is ``f F_rep(a) - U(a) G``
(:mod:`apf_mav.core.goal_scaling`); ``U`` is affine in ``a`` while the cases hold, so the
affine form and the Jacobian carry over (``J' = f J - G w^T``, ``c' = f c - U0 G``). With
``[planner.scheme] goal_accel_feedforward`` the constant ``m a_g`` joins ``f_qv``: for
``k = 2`` without repulsion the closed form becomes ``a = a_g + (F_att_q + F_att_v) / (m +
2 alpha_a)`` (no lag behind a goal at constant acceleration).

A closed-form answer is accepted only if its residual ``|a - F(a)/m|`` is at most
``tol max(1, |a|)``: that one ``a``-dependent evaluation checks the cases it assumed and the
magnitude caps. With the paper's exact switch a root need not exist (F jumps by
``eta_3 e_or`` and F_rep_q3 across ``a_ro = 0``); Newton then reports ``converged = False``
with its best iterate. With ``switch_width_a_m_s2 > 0`` F is continuous in ``a``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.field import AttractionParams
from apf_mav.core.goal_scaling import (
    GoalFactor,
    scale_yin_affine,
    scale_yin_jacobian,
    scale_yin_total,
)
from apf_mav.core.numerics import power_force, relative
from apf_mav.core.params import SchemeConfig
from apf_mav.core.repulsion import RepulsionPrep, closing_acc, repulsion_total
from apf_mav.core.repulsion_linear import repulsion_affine, repulsion_jacobian

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class YinField:
    """Eqs. (15)-(33) at one robot state, goal and obstacle set, as a function of ``a``.

    ``f_qv`` (n,): F_att_q + F_att_v, (16)-(17), plus any ``a``-independent force added
    to the field (the goal's acceleration feed-forward ``m a_g``); ``a_g`` (n,): the goal's
    acceleration; ``rep``: the repulsion's ``a``-independent half (None without obstacles);
    ``scale``: the goal factor of :mod:`apf_mav.core.goal_scaling` (None: unscaled).
    """

    att: AttractionParams
    a_g: Array
    f_qv: Array
    rep: RepulsionPrep | None
    scale: GoalFactor | None = None

    @property
    def active(self) -> NDArray[np.bool_]:
        """Which obstacles repulse (eq. (19); independent of ``a``)."""
        return self.rep.active if self.rep is not None else np.zeros(0, bool)

    def force(self, a: Array) -> Array:
        """F(a), eq. (7): (15) + (30) superposed, shape (n,)."""
        p = self.att
        # (18) F_att_a = alpha_a k ||a - a_g||^(k-1) e_arg
        f = self.f_qv + power_force(relative(a, self.a_g), p.alpha_a, p.k, p.reg_radius,
                                    p.max_force)
        if self.rep is None:
            return f
        rep = repulsion_total(self.rep, a)
        if self.scale is not None:
            rep = scale_yin_total(rep, self.rep, a, self.scale)
        return f + rep

    def jacobian(self, a: Array) -> Array:
        """dF/da (n, n) for ``k = 2``: ``-2 alpha_a I`` from (18) plus the repulsion's."""
        n = self.a_g.shape[0]
        jac = -2.0 * self.att.alpha_a * np.eye(n)
        if self.rep is not None:
            rep = repulsion_jacobian(self.rep, a)
            if self.scale is not None:
                rep = scale_yin_jacobian(rep, self.rep, a, self.scale)
            jac = jac + rep
        return jac


def solve(field: YinField, a_prev: Array, mass: float,
          scheme: SchemeConfig) -> tuple[Array, Array, bool]:
    """``(a, F(a), converged)`` with ``m a = F(a)``, warm-started at ``a_prev`` (the steps
    of the module docstring)."""
    p, rep = field.att, field.rep
    if rep is None or not rep.active.any():
        a = attraction_only_acc(_constant_force(field), field.a_g, mass, p.alpha_a, p.k)
        return a, mass * a, True
    if p.k == 2.0:
        on = _on(rep, a_prev)
        for _ in range(2):
            found = affine_balance(field, on, mass)
            if found is None:
                break
            a, f = found
            if _accepted(a, f, mass, scheme.tol_m_s2):
                return a, f, True
            on_next = _on(rep, a)
            if np.array_equal(on_next, on):
                break
            on = on_next
    else:
        a = attraction_only_acc(_constant_force(field), field.a_g, mass, p.alpha_a, p.k)
        f = field.force(a)
        if _accepted(a, f, mass, scheme.tol_m_s2):
            return a, f, True
    jac = field.jacobian if p.k == 2.0 else None
    return newton_balance(field.force, jac, a_prev, field.force(a_prev), mass, scheme,
                          continuous=rep.p.switch_width_a_m_s2 > 0.0)


def _norm(v: Array) -> float:
    """``np.linalg.norm`` of a vector, bit for bit (its own formula), without its call
    overhead."""
    return math.sqrt(float(v.dot(v)))


def _constant_force(field: YinField) -> Array:
    """F without its ``a``-dependent terms: (16) + (17) + each obstacle in case 2."""
    if field.rep is None:
        return field.f_qv
    return field.f_qv + _rep_affine(field.rep, field.scale,
                                    np.zeros_like(field.rep.active))[1]


def _rep_affine(rep: RepulsionPrep, scale: GoalFactor | None,
                on: NDArray[np.bool_]) -> tuple[Array, Array]:
    """``(J, c)`` of the (scaled) repulsion, ``F_rep = c + J a`` in the cases ``on``."""
    jac, c = repulsion_affine(rep, on)
    if scale is not None:
        jac, c = scale_yin_affine(jac, c, rep, on, scale)
    return jac, c


def _on(rep: RepulsionPrep, a: Array) -> NDArray[np.bool_]:
    """The active obstacles taken in case 1 at ``a`` (``a_ro`` past the ramp's middle)."""
    return rep.active & (closing_acc(rep, a) > 0.5 * rep.p.switch_width_a_m_s2)


def _accepted(a: Array, f: Array, mass: float, tol: float) -> bool:
    return _norm(a - f / mass) <= tol * max(1.0, _norm(a))


def affine_balance(field: YinField, on: NDArray[np.bool_],
                   mass: float) -> tuple[Array, Array] | None:
    """``(a, F(a))`` solving ``m a = F(a)`` for ``k = 2`` with the obstacles ``on`` in case
    1 and the other active ones in case 2, or None if that system is singular.

    (18) with k = 2 is ``2 alpha_a (a_g - a)``; with ``F_rep = c + J a``
    (:func:`apf_mav.core.repulsion_linear.repulsion_affine`) the balance is
    ``((m + 2 alpha_a) I - J) a = F_att_q + F_att_v + 2 alpha_a a_g + c``.
    """
    if field.rep is None:
        return None
    n = field.a_g.shape[0]
    jac, c = _rep_affine(field.rep, field.scale, on)
    two_aa = 2.0 * field.att.alpha_a
    lhs = (mass + two_aa) * np.eye(n) - jac
    rhs = field.f_qv + two_aa * field.a_g + c
    try:
        a = np.asarray(np.linalg.solve(lhs, rhs), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    if not math.isfinite(_norm(a)):
        return None
    return a, field.force(a)


def attraction_only_acc(f_rest: Array, a_g: Array, mass: float, alpha_a: float,
                        k: float) -> Array:
    """Solve ``m a = F_rest + F_att_a(a)`` (eq. 18) exactly, ``F_rest`` independent of ``a``.

    With ``d = a_g - a = s u`` (s >= 0, |u| = 1), eq. (18) gives
    ``m a_g - F_rest = (m s + alpha_a k s^(k-1)) u``, so ``u`` is along ``b = m a_g - F_rest``
    and s minimises ``phi(s) = m s^2/2 - |b| s + alpha_a s^k`` over s >= 0 (phi' = 0 is the
    force balance; s = 0, a = a_g, is the subgradient solution when k <= 1).
    For k = 2: ``a = (F_rest + 2 alpha_a a_g) / (m + 2 alpha_a)``.
    """
    b = mass * a_g - f_rest
    b_norm = _norm(b)
    if b_norm == 0.0:
        return a_g.copy()
    if k == 2.0:
        return (f_rest + 2.0 * alpha_a * a_g) / (mass + 2.0 * alpha_a)
    s = _scalar_root(b_norm, mass, alpha_a, k)
    if k < 1.0 and s > 0.0:
        phi = 0.5 * mass * s * s - b_norm * s + alpha_a * s ** k
        if phi >= 0.0:  # phi(0) = 0 is lower: stay on a = a_g
            s = 0.0
    return a_g - s * (b / b_norm)


def _scalar_root(b_norm: float, mass: float, alpha_a: float, k: float) -> float:
    """Largest s >= 0 with ``m s + alpha_a k s^(k-1) = |b|`` (0 if none), by bisection."""
    if k == 1.0:
        return max(0.0, (b_norm - alpha_a) / mass)
    hi = b_norm / mass  # h(s) >= m s, so the root is below |b| / m
    if k < 1.0 and mass * hi + alpha_a * k * hi ** (k - 1.0) < b_norm:
        return hi
    lo = 0.0
    if k < 1.0:
        # h is convex with a minimum at s_min; the larger root lies in [s_min, hi]
        lo = min(hi, (alpha_a * k * (1.0 - k) / mass) ** (1.0 / (2.0 - k)))
        if mass * lo + alpha_a * k * lo ** (k - 1.0) > b_norm:
            return 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if mass * mid + alpha_a * k * mid ** (k - 1.0) < b_norm:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def newton_balance(force: Callable[[Array], Array], jacobian: Callable[[Array], Array] | None,
                   a_prev: Array, f_prev: Array, mass: float, scheme: SchemeConfig,
                   continuous: bool) -> tuple[Array, Array, bool]:
    """Solve ``r(a) = a - F(a)/m = 0`` by Newton's method from the warm start ``a_prev``,
    globalised by Powell's dogleg trust region on ``|r|^2`` (Nocedal & Wright, Numerical
    Optimization, 2nd ed., section 4.1).

    ``jacobian`` is dF/da (analytic) or None (forward differences, n evaluations). The
    first step is the full Newton step; a step that does not lower ``|r|`` as the linear
    model predicts shrinks the region, the dogleg then bends toward steepest descent.
    Stops on convergence (``|r| <= tol max(1, |a|)``), after ``max_iter`` iterations, when
    the region collapses (no descent: a kink), and, when F is not ``continuous`` (the
    paper's exact switch: (30) jumps across ``a_ro = 0`` and no root may exist), after 3
    iterations that did not halve ``|r|``.

    Returns
    -------
    (a, force, converged)
        The last (also the best) iterate, the force there (``m (a - r)``, no extra
        evaluation) and whether it converged.
    """
    eye = np.eye(a_prev.shape[0])

    def resid(a: Array) -> Array:
        return a - force(a) / mass

    a, r = a_prev.copy(), a_prev - f_prev / mass
    norm = _norm(r)
    radius, stalls = math.inf, 0
    for _ in range(scheme.max_iter):
        if norm <= scheme.tol_m_s2 * max(1.0, _norm(a)) or stalls >= 3:
            break
        before = norm
        jac = eye - jacobian(a) / mass if jacobian is not None else fd_jacobian(resid, a, r)
        step = _dogleg(jac, r, radius)
        cand = a + step
        r_cand = resid(cand)
        n_cand = _norm(r_cand)
        predicted = norm * norm - _norm(r + jac @ step) ** 2
        actual = norm * norm - n_cand * n_cand if math.isfinite(n_cand) else -math.inf
        ratio = actual / predicted if predicted > 0.0 else -math.inf
        step_norm = _norm(step)
        if ratio < 0.25:
            radius = 0.25 * step_norm
        elif ratio > 0.75 and step_norm >= 0.99 * radius:
            radius = 2.0 * radius
        if ratio > 1e-4:
            a, r, norm = cand, r_cand, n_cand
        if not continuous:
            stalls = stalls + 1 if norm > 0.5 * before else 0
        if radius <= 1e-12 * max(1.0, _norm(a)):
            break
    converged = norm <= scheme.tol_m_s2 * max(1.0, _norm(a))
    return a, mass * (a - r), converged


def _dogleg(jac: Array, r: Array, radius: float) -> Array:
    """The dogleg step for the model ``|r + J p|^2`` within ``|p| <= radius``."""
    grad = jac.T @ r                                   # half the gradient of |r|^2
    newton: Array | None
    try:
        newton = -np.asarray(np.linalg.solve(jac, r), dtype=np.float64)
    except np.linalg.LinAlgError:
        newton = None
    n_norm = _norm(newton) if newton is not None else math.inf
    if newton is not None and n_norm <= radius:
        return newton
    if not math.isfinite(n_norm):
        newton = None
    jg = jac @ grad
    g2, jg2 = float(grad @ grad), float(jg @ jg)
    if g2 == 0.0 or jg2 == 0.0:
        return np.zeros_like(r)
    cauchy = -(g2 / jg2) * grad                        # the model's minimum along -grad
    c_norm = _norm(cauchy)
    if newton is None or c_norm >= radius:
        return cauchy * (min(radius, c_norm) / c_norm)
    # from the Cauchy point toward the Newton point, to the boundary: |c + t d| = radius
    d = newton - cauchy
    dd, cd = float(d @ d), float(cauchy @ d)
    t = (-cd + math.sqrt(cd * cd + dd * (radius * radius - c_norm * c_norm))) / dd
    return cauchy + t * d


def fd_jacobian(resid: Callable[[Array], Array], a: Array, r: Array) -> Array:
    """Forward-difference Jacobian of ``resid`` at ``a`` (``r = resid(a)``)."""
    n = a.shape[0]
    h = 1e-7 * max(1.0, _norm(a))
    jac = np.empty((n, n))
    for col in range(n):
        e = np.zeros(n)
        e[col] = h
        jac[:, col] = (resid(a + e) - r) / h
    return jac
