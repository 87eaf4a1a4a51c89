"""Baseline potential fields: Khatib (1986) and Ge & Cui (2002).

Pure numpy, n-dimensional, vectorised over obstacles, with the same numerical safety
contract as ``apf_mav.core.field`` (finite output for finite input: relative vectors
clipped at 1e100, each term's magnitude capped at ``max_force``, distances clamped at
``min_distance_m`` where they divide; same fallback direction when ``q == q_obs``).

Distances are measured from the robot's surface, as in Yin 2009's eq. (19):
``rho = ||q - q_obs|| - R_rob`` with ``q_obs`` the obstacle's closest boundary point.
(Khatib and Ge & Cui treat the robot as a point; with ``R_rob = 0`` the formulas are
theirs exactly.)

Khatib 1986, Yin's eqs. (1)-(4)::

    U_att = 1/2 xi ||q - q_g||^2                  F_att = xi (q_g - q)
    U_rep = 1/2 eta (1/rho - 1/rho_0)^2           F_rep = eta (1/rho - 1/rho_0) / rho^2 e_or
            (rho <= rho_0, else 0)

Ge & Cui 2002 ("Dynamic motion planning for mobile robots using potential field
method", Autonomous Robots 13:207-222). Attraction, Yin's eq. (10)::

    U_att = alpha_p ||q - q_g||^m + alpha_v ||v - v_g||^n

Repulsion with the braking distance ``rho_m = v_ro^2 / (2 a_max)`` (``rho_s = rho``)::

    U_rep = 0                                      rho_s - rho_m >= rho_0 or v_ro <= 0
          = eta (1/(rho_s - rho_m) - 1/rho_0)      0 < rho_s - rho_m < rho_0 and v_ro > 0
          = undefined (collision unavoidable)      rho_s <= rho_m and v_ro > 0

The force is the negative gradient in position *and* velocity,
``F = -grad_q U - grad_v U`` (Ge & Cui's definition), derived here with ``q_obs`` held
fixed. With ``g = rho_s - rho_m``: ``grad_q rho_s = e_or``, ``grad_q v_ro = -v_perp/rho``
(Yin's (28)), ``grad_v v_ro = e_ro``, so ::

    -grad_q U = eta/g^2 (e_or + v_ro v_perp / (a_max rho))
    -grad_v U = eta/g^2 (v_ro / a_max) e_or
    F_rep1 = -eta/g^2 (1 + v_ro/a_max) e_ro             (along the line, away)
    F_rep2 =  eta v_ro ||v_perp|| / (rho a_max g^2) n_perp   (sideways, detour)

where ``rho`` is the centre distance ``||q - q_obs||`` (Ge & Cui print ``rho_s``: the same
for their point robot). When the collision is unavoidable the force is the maximal
finite braking force ``max_force e_or``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.field import AttractionTerms
from apf_mav.core.numerics import (
    DEFAULT_MAX_FORCE,
    DEFAULT_MIN_DISTANCE_M,
    DEFAULT_REG_RADIUS,
    DISTANCE_RANGE,
    EXPONENT_RANGE,
    GAIN_RANGE,
    MAX_FORCE_RANGE,
    MIN_DISTANCE_RANGE,
    REG_RADIUS_RANGE,
    as_radius,
    as_rows,
    as_vector,
    check_range,
    norm_rows,
    power_force,
    power_potential,
    relative,
    scaled_rows,
    unit_rows,
)
from apf_mav.core.repulsion import ObstacleFrame, obstacle_frame

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class KhatibParams:
    """Khatib 1986 gains: ``xi`` (attraction), ``eta`` (repulsion), ``rho_0`` (m)."""

    xi: float
    eta: float
    rho_0: float
    min_distance_m: float = DEFAULT_MIN_DISTANCE_M
    max_force: float = DEFAULT_MAX_FORCE

    def __post_init__(self) -> None:
        check_range(self, ("xi", "eta"), GAIN_RANGE)
        check_range(self, ("rho_0",), DISTANCE_RANGE)
        check_range(self, ("min_distance_m",), MIN_DISTANCE_RANGE)
        check_range(self, ("max_force",), MAX_FORCE_RANGE)


@dataclass(frozen=True, slots=True)
class KhatibRepulsionTerms:
    """Eq. (4) per obstacle ``f`` (m, n), ``active`` (m,), surface distance (m,), sum (n,)."""

    f: Array
    active: NDArray[np.bool_]
    surface_dist_m: Array
    total: Array


@dataclass(frozen=True, slots=True)
class GeCuiParams:
    """Ge & Cui 2002 gains.

    ``alpha_p, alpha_v`` attraction gains, ``m, n`` their exponents, ``eta`` repulsion
    gain, ``rho_0`` influence distance (m), ``a_max`` the robot's maximum braking
    acceleration (m/s^2) in the braking distance ``rho_m = v_ro^2 / (2 a_max)``.
    """

    alpha_p: float
    alpha_v: float
    m: float
    n: float
    eta: float
    rho_0: float
    a_max: float
    reg_radius: float = DEFAULT_REG_RADIUS
    min_distance_m: float = DEFAULT_MIN_DISTANCE_M
    max_force: float = DEFAULT_MAX_FORCE

    def __post_init__(self) -> None:
        check_range(self, ("alpha_p", "alpha_v", "eta"), GAIN_RANGE)
        check_range(self, ("m", "n"), EXPONENT_RANGE)
        check_range(self, ("rho_0", "a_max"), DISTANCE_RANGE)
        check_range(self, ("reg_radius",), REG_RADIUS_RANGE)
        check_range(self, ("min_distance_m",), MIN_DISTANCE_RANGE)
        check_range(self, ("max_force",), MAX_FORCE_RANGE)


@dataclass(frozen=True, slots=True)
class GeCuiRepulsionTerms:
    """Ge & Cui repulsion per obstacle (rows (m, n)) and superposed (``total`` (n,)).

    ``f_rep1`` + ``f_rep2`` is each obstacle's force; ``f_q = -grad_q U`` and
    ``f_v = -grad_v U`` split it by variable (equal sums up to the magnitude caps).
    ``unavoidable`` (m,): closing with ``rho_s <= rho_m`` (the maximal braking force is
    applied). ``braking_dist_m`` (m,) is ``rho_m`` (0 when not closing).
    """

    f_rep1: Array
    f_rep2: Array
    f_q: Array
    f_v: Array
    active: NDArray[np.bool_]
    unavoidable: NDArray[np.bool_]
    surface_dist_m: Array
    v_ro: Array
    braking_dist_m: Array
    total: Array


# ---------------------------------------------------------------------------------------
# Khatib 1986


def khatib_attraction(q: Array, q_g: Array, p: KhatibParams) -> Array:
    """Eq. (2): ``F_att = xi (q_g - q)``, shape (n,), magnitude capped."""
    q = as_vector(q, "q")
    return khatib_attraction_unchecked(q, as_vector(q_g, "q_g", q.shape[0]), p)


def khatib_attraction_unchecked(q: Array, q_g: Array, p: KhatibParams) -> Array:
    """:func:`khatib_attraction` for trusted inputs (finite float arrays, one shape)."""
    return power_force(relative(q, q_g), 0.5 * p.xi, 2.0, DEFAULT_REG_RADIUS, p.max_force)


def khatib_attraction_potential(q: Array, q_g: Array, p: KhatibParams) -> float:
    """Eq. (1): ``1/2 xi ||q - q_g||^2``."""
    q = as_vector(q, "q")
    return power_potential(relative(q, as_vector(q_g, "q_g", q.shape[0])), 0.5 * p.xi, 2.0)


def _khatib_frame(q: Array, q_obs: Array, r_rob: float,
                  inside: NDArray[np.bool_] | None) -> tuple[Array, Array]:
    zeros = np.zeros_like(q_obs)
    fr = obstacle_frame(q, np.zeros_like(q), q_obs, zeros, r_rob, inside)
    return fr.e_ro, fr.surface


def khatib_repulsion(q: Array, q_obs: Array, r_rob: float, p: KhatibParams,
                     inside: NDArray[np.bool_] | None = None) -> KhatibRepulsionTerms:
    """Eq. (4) per obstacle and superposed.

    Parameters
    ----------
    q : array (n,)
        Robot centre, m.
    q_obs : array (m, n)
        Closest boundary point of each obstacle, m.
    r_rob : float
        Robot radius, m (``rho = ||q - q_obs|| - r_rob``).
    p : KhatibParams
    inside : array (m,) of bool, optional
        Obstacles holding the robot centre (see ``repulsion.obstacle_frame``).
    """
    qq = as_vector(q, "q")
    return khatib_repulsion_unchecked(qq, as_rows(q_obs, "q_obs", qq.shape[0]),
                                      as_radius(r_rob, "r_rob"), p, inside)


def khatib_repulsion_unchecked(q: Array, q_obs: Array, r_rob: float, p: KhatibParams,
                               inside: NDArray[np.bool_] | None = None
                               ) -> KhatibRepulsionTerms:
    """:func:`khatib_repulsion` for trusted inputs (finite, shapes (n,), (m, n))."""
    e_ro, surface = _khatib_frame(q, q_obs, r_rob, inside)
    rho = np.maximum(surface, p.min_distance_m)
    active = surface <= p.rho_0
    with np.errstate(over="ignore"):
        # (4) F_rep = eta (1/rho - 1/rho_0) (1/rho^2) (q - q_c)/||q - q_c||
        mag = p.eta * (1.0 / rho - 1.0 / p.rho_0) / rho / rho
    f = np.where(active[:, None], scaled_rows(np.maximum(mag, 0.0), -e_ro, p.max_force), 0.0)
    return KhatibRepulsionTerms(f=f, active=active, surface_dist_m=surface, total=f.sum(axis=0))


def khatib_repulsion_potential(q: Array, q_obs: Array, r_rob: float, p: KhatibParams,
                               inside: NDArray[np.bool_] | None = None) -> Array:
    """Eq. (3) per obstacle, (m,): ``1/2 eta (1/rho - 1/rho_0)^2`` within ``rho_0``."""
    qq = as_vector(q, "q")
    _, surface = _khatib_frame(qq, as_rows(q_obs, "q_obs", qq.shape[0]),
                               as_radius(r_rob, "r_rob"), inside)
    rho = np.maximum(surface, p.min_distance_m)
    return np.where(surface <= p.rho_0, 0.5 * p.eta * (1.0 / rho - 1.0 / p.rho_0) ** 2, 0.0)


# ---------------------------------------------------------------------------------------
# Ge & Cui 2002


def ge_cui_attraction(q: Array, v: Array, q_g: Array, v_g: Array,
                      p: GeCuiParams) -> AttractionTerms:
    """Ge & Cui's position + velocity attraction (Yin's eq. (10) form).

    ``f_q = alpha_p m ||q - q_g||^(m-1)`` toward ``q_g``, ``f_v = alpha_v n ||v -
    v_g||^(n-1)`` along ``v_g - v``; ``f_a`` is zero. Same zero and regularisation rules
    as ``field.attraction``.
    """
    q = as_vector(q, "q")
    nd = q.shape[0]
    return ge_cui_attraction_unchecked(q, as_vector(v, "v", nd), as_vector(q_g, "q_g", nd),
                                       as_vector(v_g, "v_g", nd), p)


def ge_cui_attraction_unchecked(q: Array, v: Array, q_g: Array, v_g: Array,
                                p: GeCuiParams) -> AttractionTerms:
    """:func:`ge_cui_attraction` for trusted inputs (finite float arrays, one shape)."""
    f_q = power_force(relative(q, q_g), p.alpha_p, p.m, p.reg_radius, p.max_force)
    f_v = power_force(relative(v, v_g), p.alpha_v, p.n, p.reg_radius, p.max_force)
    return AttractionTerms(f_q=f_q, f_v=f_v, f_a=np.zeros(q.shape[0]), total=f_q + f_v)


def ge_cui_attraction_potential(q: Array, v: Array, q_g: Array, v_g: Array,
                                p: GeCuiParams) -> float:
    """Eq. (10): ``alpha_p ||q - q_g||^m + alpha_v ||v - v_g||^n``."""
    q = as_vector(q, "q")
    nd = q.shape[0]
    return (power_potential(relative(q, as_vector(q_g, "q_g", nd)), p.alpha_p, p.m)
            + power_potential(relative(as_vector(v, "v", nd), as_vector(v_g, "v_g", nd)),
                              p.alpha_v, p.n))


def _ge_cui_frame(q: Array, v: Array, q_obs: Array, v_obs: Array, r_rob: float,
                  inside: NDArray[np.bool_] | None, p: GeCuiParams
                  ) -> tuple[ObstacleFrame, Array, Array, NDArray[np.bool_], NDArray[np.bool_]]:
    fr = obstacle_frame(q, v, q_obs, v_obs, r_rob, inside)
    closing = fr.v_ro > 0.0
    rho_m = np.where(closing, fr.v_ro * fr.v_ro / (2.0 * p.a_max), 0.0)
    gap = fr.surface - rho_m
    unavoidable = closing & (gap <= 0.0)
    regular = closing & (gap > 0.0) & (gap < p.rho_0)
    return fr, rho_m, gap, regular, unavoidable


def _ge_cui_checked(q: object, v: object, q_obs: object, v_obs: object,
                    r_rob: float) -> tuple[Array, Array, Array, Array, float]:
    qq = as_vector(q, "q")
    nd = qq.shape[0]
    qo = as_rows(q_obs, "q_obs", nd)
    return (qq, as_vector(v, "v", nd), qo, as_rows(v_obs, "v_obs", nd, qo.shape[0]),
            as_radius(r_rob, "r_rob"))


def ge_cui_repulsion(q: Array, v: Array, q_obs: Array, v_obs: Array, r_rob: float,
                     p: GeCuiParams,
                     inside: NDArray[np.bool_] | None = None) -> GeCuiRepulsionTerms:
    """Ge & Cui's repulsion per obstacle and superposed (see the module docstring).

    Parameters
    ----------
    q, v : array (n,)
        Robot centre (m) and velocity (m/s).
    q_obs, v_obs : array (m, n)
        Each obstacle's closest boundary point and its velocity.
    r_rob : float
        Robot radius, m (``rho_s = ||q - q_obs|| - r_rob``).
    p : GeCuiParams
    inside : array (m,) of bool, optional
        Obstacles holding the robot centre (see ``repulsion.obstacle_frame``).
    """
    return ge_cui_repulsion_unchecked(*_ge_cui_checked(q, v, q_obs, v_obs, r_rob), p, inside)


def ge_cui_repulsion_unchecked(q: Array, v: Array, q_obs: Array, v_obs: Array, r_rob: float,
                               p: GeCuiParams, inside: NDArray[np.bool_] | None = None
                               ) -> GeCuiRepulsionTerms:
    """:func:`ge_cui_repulsion` for trusted inputs (finite, shapes (n,), (m, n))."""
    fr, rho_m, gap, regular, unavoidable = _ge_cui_frame(q, v, q_obs, v_obs, r_rob, inside, p)
    e_or = -fr.e_ro
    g = np.maximum(gap, p.min_distance_m)
    rho = np.maximum(fr.rho, p.min_distance_m)
    vpn = norm_rows(fr.v_perp)
    with np.errstate(over="ignore"):
        coef = p.eta / g / g
        ratio = fr.v_ro / p.a_max
        f_rep1 = scaled_rows(coef * (1.0 + ratio), e_or, p.max_force)
        f_rep2 = scaled_rows(coef * ratio * vpn / rho, unit_rows(fr.v_perp, vpn), p.max_force)
        f_q = scaled_rows(coef, e_or, p.max_force) + f_rep2        # -grad_q U
        f_v = scaled_rows(coef * ratio, e_or, p.max_force)         # -grad_v U
    reg = regular[:, None]
    brake = p.max_force * e_or
    f_rep1 = np.where(reg, f_rep1, np.where(unavoidable[:, None], brake, 0.0))
    f_rep2, f_q, f_v = (np.where(reg, f, 0.0) for f in (f_rep2, f_q, f_v))
    active = regular | unavoidable
    return GeCuiRepulsionTerms(f_rep1=f_rep1, f_rep2=f_rep2, f_q=f_q, f_v=f_v, active=active,
                               unavoidable=unavoidable, surface_dist_m=fr.surface,
                               v_ro=fr.v_ro, braking_dist_m=rho_m,
                               total=(f_rep1 + f_rep2).sum(axis=0))


def ge_cui_repulsion_potential(q: Array, v: Array, q_obs: Array, v_obs: Array, r_rob: float,
                               p: GeCuiParams,
                               inside: NDArray[np.bool_] | None = None) -> Array:
    """Ge & Cui's repulsive potential per obstacle, (m,); ``inf`` where it is undefined
    (collision unavoidable)."""
    _, _, gap, regular, unavoidable = _ge_cui_frame(*_ge_cui_checked(q, v, q_obs, v_obs, r_rob),
                                                    inside, p)
    g = np.maximum(gap, p.min_distance_m)
    u = np.where(regular, p.eta * (1.0 / g - 1.0 / p.rho_0), 0.0)
    return np.where(unavoidable, np.inf, u)
