"""Yin, Yin & Lin (2009) repulsion, eqs. (19)-(33), with an optional smooth switch.

Pure numpy, n-dimensional, vectorised over m obstacles; the numerical safety contract of
``apf_mav.core.field`` (finite output for finite input) holds here too. ``repulsion`` and
``repulsion_potential`` are the checked public functions; the planner calls the trusted
split below them once its inputs are checked: :func:`prepare_repulsion` (everything that
does not depend on the robot acceleration ``a``, once per tick) and
:func:`repulsion_terms` (the ``a``-dependent rest), so the implicit solve evaluates the
expensive half once. Its linearisations in ``a`` (for the implicit solve's Newton step)
are in :mod:`apf_mav.core.repulsion_linear`.

The potential, with the switch widths ``w_v`` (m/s) and ``w_a`` (m/s^2)::

    U_rep = s(v_ro) [eta_1 (1/(rho_obs - R_rob) - 1/rho_0) + eta_2 v_ro + eta_3 g(a_ro)]
            for rho_obs - R_rob <= rho_0, else 0

    s(v_ro) = 0 (v_ro <= 0), 1 (v_ro >= w_v), 3t^2 - 2t^3 with t = v_ro / w_v between
    g(a_ro) = 0 (a_ro <= 0), a_ro - w_a / 2 (a_ro >= w_a), a_ro^2 / (2 w_a) between

``s`` and ``g`` are C^1, with ``g' = clip(a_ro / w_a, 0, 1)``. With ``w_v = w_a = 0``,
``s`` is the step H(v_ro) and ``g = max(a_ro, 0)``: exactly eq. (19)'s three cases (the
paper's switch, the default). The forces are ``-grad`` of it with ``q_obs`` held fixed (as
the paper derives (31)-(33)); ``B`` is the bracket, ``u = e_or + v_perp / rho``::

    F_rep_q1 = s eta_1 / (rho_obs - R_rob)^2 e_or                     (31)
    F_rep_q2 = s eta_2 v_perp / rho                                   (31), (28)
    F_rep_q3 = s g' eta_3 a_perp / rho                                (31), (29)
    F_rep_v  = s eta_2 e_or                                           (32)
    F_rep_a  = s g' eta_3 e_or                                        (33)
    F_rep_sw = s' B u      the switch's own gradient (0 when w_v = 0)

Why smooth: at ``a_ro = 0`` the exact (30) drops F_rep_q3 and F_rep_a (eta_3 e_or, a jump),
so the implicit ``m a = F(a)`` can have no solution (the planner then reports
``converged = False``); with ``w_a > 0`` F is continuous in ``a`` and the balance has a
root. ``w_v > 0`` likewise makes F continuous in ``v`` (the exact switch turns
eta_1 / s^2 + eta_2 on and off at ``v_ro = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.numerics import (
    DEFAULT_MAX_FORCE,
    DEFAULT_MIN_DISTANCE_M,
    DISTANCE_RANGE,
    GAIN_RANGE,
    MAX_FORCE_RANGE,
    MIN_DISTANCE_RANGE,
    as_radius,
    check_obstacle_inputs,
    check_range,
    norm_rows,
    relative,
    scaled_rows,
    unit_rows,
)
from apf_mav.core.repulsion_floats import FewRows, few_rows, few_rows_total

Array = NDArray[np.float64]

#: Accepted switch widths (0 = the paper's exact switch), m/s and m/s^2.
SWITCH_WIDTH_RANGE = (0.0, 1e6)


@dataclass(frozen=True, slots=True)
class RepulsionParams:
    """Gains and influence distance of eq. (19), and the switch widths.

    Attributes
    ----------
    eta_1, eta_2, eta_3 : float
        Gains on the inverse surface distance, the closing speed and the closing
        acceleration (> 0).
    rho_0 : float
        Influence distance, m, measured from the robot's surface (``rho_obs - R_rob``).
    min_distance_m : float
        Lower clamp of distances where they divide (see ``apf_mav.core.field``).
    max_force : float
        Cap on each term's magnitude.
    switch_width_v_m_s, switch_width_a_m_s2 : float
        ``w_v``, ``w_a`` of the module docstring; 0 is the paper's exact switch.
    """

    eta_1: float
    eta_2: float
    eta_3: float
    rho_0: float
    min_distance_m: float = DEFAULT_MIN_DISTANCE_M
    max_force: float = DEFAULT_MAX_FORCE
    switch_width_v_m_s: float = 0.0
    switch_width_a_m_s2: float = 0.0

    def __post_init__(self) -> None:
        check_range(self, ("eta_1", "eta_2", "eta_3"), GAIN_RANGE)
        check_range(self, ("rho_0",), DISTANCE_RANGE)
        check_range(self, ("min_distance_m",), MIN_DISTANCE_RANGE)
        check_range(self, ("max_force",), MAX_FORCE_RANGE)
        check_range(self, ("switch_width_v_m_s", "switch_width_a_m_s2"), SWITCH_WIDTH_RANGE)


@dataclass(frozen=True, slots=True)
class RepulsionTerms:
    """Eqs. (30)-(33) per obstacle (rows, shape (m, n)) and superposed (``total``, (n,)).

    ``case`` (m,): eq. (19)'s case, 1 (closing, ``a_ro > 0``), 2 (closing, ``a_ro <= 0``)
    or 3 (inactive: out of range or receding); ``active`` is ``case != 3``.
    ``surface_dist_m`` (m,): the unclamped ``rho_obs - R_rob``; ``v_ro``, ``a_ro`` (m,);
    ``f_sw``: the smooth switch's gradient term (zero with the exact switch).
    """

    f_q1: Array
    f_q2: Array
    f_q3: Array
    f_v: Array
    f_a: Array
    case: NDArray[np.int64]
    active: NDArray[np.bool_]
    surface_dist_m: Array
    v_ro: Array
    a_ro: Array
    total: Array
    f_sw: Array


@dataclass(frozen=True, slots=True)
class ObstacleFrame:
    """Per-obstacle relative kinematics shared by Yin's and the baselines' repulsions.

    ``e_ro`` (m, n) unit vectors robot -> obstacle point; ``rho`` (m,) centre distance
    ``||q - q_obs||`` (unclamped); ``surface`` (m,) ``rho - R_rob`` (negative when
    overlapping or when the robot centre is inside); ``dv`` (m, n) relative velocity;
    ``v_ro`` (m,) its component along ``e_ro`` (20); ``v_perp`` (m, n) the perpendicular
    part (26).
    """

    e_ro: Array
    rho: Array
    surface: Array
    dv: Array
    v_ro: Array
    v_perp: Array


def obstacle_frame(q: Array, v: Array, q_obs: Array, v_obs: Array, r_rob: float,
                   inside: NDArray[np.bool_] | None = None) -> ObstacleFrame:
    """Relative kinematics of the robot to each obstacle point (trusted inputs).

    ``inside`` (m,) marks obstacles whose interior holds the robot centre (``q_obs`` is then
    the nearest boundary point, the way out): ``e_ro`` is flipped to point from ``q_obs``
    to ``q`` so that ``e_or`` pushes toward the way out, and the surface distance is
    ``-rho - R_rob``. When ``q == q_obs`` exactly, ``e_ro`` is taken along the closing
    motion ``v - v_obs``, else +x.
    """
    w = relative(q_obs, q[None, :])                      # q_obs - q
    dv = relative(v[None, :], v_obs)                     # v - v_obs
    rho = norm_rows(w)
    e_ro = unit_rows(w, rho)
    zero = rho == 0.0
    if np.any(zero):
        dvn = norm_rows(dv)
        fallback = unit_rows(dv, dvn)
        fallback[dvn == 0.0, 0] = 1.0
        e_ro = np.where(zero[:, None], fallback, e_ro)
    surface = rho - r_rob
    if inside is not None:
        flip = np.asarray(inside, dtype=bool)
        e_ro = np.where(flip[:, None], -e_ro, e_ro)
        surface = np.where(flip, -rho - r_rob, surface)
    v_ro = np.einsum("ij,ij->i", dv, e_ro)                # (20)
    v_perp = dv - v_ro[:, None] * e_ro                    # (26)
    return ObstacleFrame(e_ro=e_ro, rho=rho, surface=surface, dv=dv, v_ro=v_ro,
                         v_perp=v_perp)


# -- the switch of (19) ---------------------------------------------------------------------


def switch(v_ro: Array, in_range: NDArray[np.bool_], width: float) -> tuple[Array, Array]:
    """``(s, s')`` of the module docstring per obstacle; 0 out of range."""
    if width == 0.0:
        return (in_range & (v_ro > 0.0)).astype(np.float64), np.zeros_like(v_ro)
    t = np.clip(v_ro / width, 0.0, 1.0)
    on = in_range.astype(np.float64)
    return on * t * t * (3.0 - 2.0 * t), on * 6.0 * t * (1.0 - t) / width


def case_ramp(a_ro: Array, width: float) -> tuple[Array, Array, Array]:
    """``(g, g', g'')`` of the module docstring per obstacle (``g''`` 0 outside the ramp)."""
    if width == 0.0:
        pos = a_ro > 0.0
        return np.where(pos, a_ro, 0.0), pos.astype(np.float64), np.zeros_like(a_ro)
    t = np.clip(a_ro / width, 0.0, 1.0)
    g = np.where(a_ro >= width, a_ro - 0.5 * width, 0.5 * width * t * t)
    ramp = (a_ro > 0.0) & (a_ro < width)
    return g, t, np.where(ramp, 1.0 / width, 0.0)


# -- the trusted split: a-independent preparation, a-dependent terms ------------------------


@dataclass(frozen=True, slots=True)
class RepulsionPrep:
    """Eqs. (19)-(33) at one robot position and velocity: every ``a``-independent part.

    Rows (m, n), per obstacle (m,). ``s``, ``ds``: the switch and its slope; ``bracket0``:
    ``eta_1 (1/s - 1/rho_0) + eta_2 v_ro`` (B without its ``a`` term); ``rho_c``: the
    clamped ``||q - q_obs||`` of (31); ``u = e_or + v_perp / rho_c``; ``f_q1``, ``f_q2``,
    ``f_v``: F_rep_q1, F_rep_q2, F_rep_v weighted by ``s``, and ``f_q12`` the first two's
    sum; ``f_sw0`` the switch gradient's ``a``-independent part ``s' bracket0 u`` (None
    with the exact switch).
    """

    p: RepulsionParams
    e_ro: Array
    e_or: Array
    rho_c: Array
    surface: Array
    v_ro: Array
    s: Array
    ds: Array
    bracket0: Array
    u: Array
    f_q1: Array
    f_q2: Array
    f_q12: Array
    f_v: Array
    f_sw0: Array | None
    a_obs: Array
    active: NDArray[np.bool_]
    few: FewRows | None = None


def prepare_repulsion(q: Array, v: Array, q_obs: Array, v_obs: Array, a_obs: Array,
                      r_rob: float, p: RepulsionParams,
                      inside: NDArray[np.bool_] | None = None) -> RepulsionPrep:
    """The ``a``-independent half of :func:`repulsion` (trusted, checked inputs)."""
    fr = obstacle_frame(q, v, q_obs, v_obs, r_rob, inside)
    s_w, ds = switch(fr.v_ro, fr.surface <= p.rho_0, p.switch_width_v_m_s)   # (19)
    e_or = -fr.e_ro
    s = np.maximum(fr.surface, p.min_distance_m)
    rho = np.maximum(fr.rho, p.min_distance_m)
    with np.errstate(over="ignore"):
        # (31) F_rep_q1 = eta_1 / (rho_obs - R_rob)^2 e_or
        f_q1 = scaled_rows(p.eta_1 / s / s, e_or, p.max_force)
        # (31) F_rep_q2 = eta_2 v_ro_perp e_ro_perp / ||q - q_obs||   (= -eta_2 grad_q v_ro, (28))
        vpn = norm_rows(fr.v_perp)
        f_q2 = scaled_rows(p.eta_2 * vpn / rho, unit_rows(fr.v_perp, vpn), p.max_force)
        bracket0 = p.eta_1 * (1.0 / s - 1.0 / p.rho_0) + p.eta_2 * fr.v_ro
    f_v = min(p.eta_2, p.max_force) * e_or                 # (32) F_rep_v = eta_2 e_or
    w = s_w[:, None]
    u = e_or + fr.v_perp / rho[:, None]
    f_sw0 = None
    if p.switch_width_v_m_s > 0.0:
        with np.errstate(over="ignore"):
            f_sw0 = _along(ds * bracket0, u, p.max_force)
    f_q1, f_q2 = w * f_q1, w * f_q2
    f_q12, f_v, active = f_q1 + f_q2, w * f_v, s_w > 0.0
    return RepulsionPrep(p=p, e_ro=fr.e_ro, e_or=e_or, rho_c=rho, surface=fr.surface,
                         v_ro=fr.v_ro, s=s_w, ds=ds, bracket0=bracket0, u=u, f_q1=f_q1,
                         f_q2=f_q2, f_q12=f_q12, f_v=f_v, f_sw0=f_sw0, a_obs=a_obs,
                         active=active,
                         few=few_rows(active, fr.e_ro, e_or, a_obs, s_w, rho, f_q12, f_v, ds,
                                       bracket0, u))


def _along(mag: Array, u: Array, max_force: float) -> Array:
    """Rows ``mag * u`` for ``mag >= 0`` (m,), the magnitude capped at ``max_force``."""
    un = norm_rows(u)
    return scaled_rows(mag * un, unit_rows(u, un), max_force)


def closing_acc(prep: RepulsionPrep, a: Array) -> Array:
    """``a_ro = (a - a_obs)^T e_ro`` (21) per obstacle."""
    return np.einsum("ij,ij->i", relative(a[None, :], prep.a_obs), prep.e_ro)


def repulsion_terms(prep: RepulsionPrep, a: Array) -> RepulsionTerms:
    """Eqs. (30)-(33) at robot acceleration ``a`` (n,), from the prepared half."""
    p = prep.p
    da = relative(a[None, :], prep.a_obs)                # a - a_obs
    a_ro = np.einsum("ij,ij->i", da, prep.e_ro)          # (21)
    a_perp = da - a_ro[:, None] * prep.e_ro              # (27)
    g, dg, _ = case_ramp(a_ro, p.switch_width_a_m_s2)
    w = (prep.s * dg)[:, None]
    with np.errstate(over="ignore"):
        # (31) F_rep_q3 = eta_3 a_ro_perp e_ro_perp / ||q - q_obs||   (= -eta_3 grad_q a_ro, (29))
        apn = norm_rows(a_perp)
        f_q3 = w * scaled_rows(p.eta_3 * apn / prep.rho_c, unit_rows(a_perp, apn), p.max_force)
    f_a = w * (min(p.eta_3, p.max_force) * prep.e_or)   # (33) F_rep_a = eta_3 e_or
    total_rows = prep.f_q12 + f_q3 + prep.f_v + f_a      # (30)
    if prep.f_sw0 is None:
        f_sw = np.zeros_like(f_a)
    else:
        with np.errstate(over="ignore"):
            f_sw = _along(prep.ds * (prep.bracket0 + p.eta_3 * g), prep.u, p.max_force)
        total_rows = total_rows + f_sw
    active = prep.active
    case1 = active & (a_ro > 0.0)
    case = np.where(case1, 1, np.where(active, 2, 3)).astype(np.int64)
    return RepulsionTerms(f_q1=prep.f_q1, f_q2=prep.f_q2, f_q3=f_q3, f_v=prep.f_v,
                          f_a=f_a, case=case, active=active, surface_dist_m=prep.surface,
                          v_ro=prep.v_ro, a_ro=a_ro, total=total_rows.sum(axis=0),  # superposed
                          f_sw=f_sw)


def repulsion_total(prep: RepulsionPrep, a: Array) -> Array:
    """``repulsion_terms(prep, a).total`` (eq. (30) superposed), the same floats: only the
    repulsing rows add to it (the others are exactly zero), and with at most
    :data:`~apf_mav.core.repulsion_floats.FEW_ROWS` of them the same operations run, in the
    same order, on plain floats (:mod:`apf_mav.core.repulsion_floats`)."""
    few = prep.few
    if few is not None:
        p = prep.p
        total = few_rows_total(few, a.tolist(), p.switch_width_a_m_s2, p.eta_3, p.max_force,
                               prep.f_sw0 is not None)
        if total is not None:
            return np.array(total)
    return repulsion_terms(prep, a).total  # many rows, or the clipped case: numpy's path


# -- the checked public functions ---------------------------------------------------------


def repulsion(q: Array, v: Array, a: Array, q_obs: Array, v_obs: Array, a_obs: Array,
              r_rob: float, p: RepulsionParams,
              inside: NDArray[np.bool_] | None = None) -> RepulsionTerms:
    """Repulsive force of eqs. (19)-(33), per obstacle and superposed.

    Parameters
    ----------
    q, v, a : array (n,)
        Robot centre position (m), velocity (m/s), acceleration (m/s^2).
    q_obs, v_obs, a_obs : array (m, n)
        Each obstacle's closest boundary point and its velocity and acceleration.
    r_rob : float
        Robot radius, m.
    p : RepulsionParams
    inside : array (m,) of bool, optional
        Obstacles whose interior holds the robot centre (see ``obstacle_frame``).

    Returns
    -------
    RepulsionTerms
        Finite for any finite input (see ``apf_mav.core.field`` for the clamps).
    """
    q, v, a, q_obs, v_obs, a_obs = check_obstacle_inputs(q, v, a, q_obs, v_obs, a_obs)
    prep = prepare_repulsion(q, v, q_obs, v_obs, a_obs, as_radius(r_rob, "r_rob"), p, inside)
    return repulsion_terms(prep, a)


def repulsion_potential(q: Array, v: Array, a: Array, q_obs: Array, v_obs: Array,
                        a_obs: Array, r_rob: float, p: RepulsionParams,
                        inside: NDArray[np.bool_] | None = None) -> Array:
    """Eq. (19) (smoothed as the module docstring says) per obstacle, shape (m,).

    ``q_obs`` is held fixed (as in the paper's derivation). The surface distance is clamped
    at ``min_distance_m`` as in ``repulsion`` so the value is finite when touching.
    """
    q, v, a, q_obs, v_obs, a_obs = check_obstacle_inputs(q, v, a, q_obs, v_obs, a_obs)
    fr = obstacle_frame(q, v, q_obs, v_obs, as_radius(r_rob, "r_rob"), inside)
    s_w, _ = switch(fr.v_ro, fr.surface <= p.rho_0, p.switch_width_v_m_s)
    a_ro = np.einsum("ij,ij->i", relative(a[None, :], a_obs), fr.e_ro)
    g, _, _ = case_ramp(a_ro, p.switch_width_a_m_s2)
    s = np.maximum(fr.surface, p.min_distance_m)
    u = p.eta_1 * (1.0 / s - 1.0 / p.rho_0) + p.eta_2 * fr.v_ro + p.eta_3 * g
    return np.where(s_w > 0.0, s_w * u, 0.0)
