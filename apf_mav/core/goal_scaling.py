"""GNRON-free repulsion: every model's repulsion scaled by the distance to the goal.

The problem ("goal non-reachable with obstacles nearby", GNRON): when the goal lies within
an obstacle's influence range, the repulsion is not zero there, so the goal is not the
minimum of the total potential and the robot settles short of it. In Yin's field (19) it
is worse than in Khatib's: the closing-speed term ``eta_2 v_ro`` has the gradient
``F_rep_v = eta_2 e_or`` (32), a push of fixed size ``eta_2`` whenever the robot closes on
an obstacle within ``rho_0``, so the robot cannot approach a goal on the obstacle's side
unless the attraction ``2 alpha_q |q - q_g|`` exceeds ``eta_1 / s^2 + eta_2``: it settles
``(eta_1 / s^2 + eta_2) / (2 alpha_q)`` from the goal (0.86-1.0 m on the benchmark's
goal-behind family, ``eta_2 = 60``, ``alpha_q = 12``).

Ge & Cui (2000, "New potential functions for mobile robot path planning", IEEE T-RA 16(5),
615-620) multiply the repulsive potential by a power of the goal distance,
``U' = U_rep rho_g^n``, so that it vanishes at the goal and the goal is the global
minimum. The dynamic form used here (derived for Yin's potential, which depends on the
robot's position, velocity and acceleration):

- the goal distance in the state space of the attraction (8), position and velocity:
  ``d^2 = |q - q_g|^2 + tau^2 |v - v_g|^2`` (``tau`` in seconds turns a velocity
  mismatch into metres). ``d = 0`` exactly where the attraction's position and velocity
  terms vanish; a robot that passes the goal's position fast still has ``d = tau |v - v_g|``
  and keeps its repulsion;
- the factor, normalised so that far from the goal the field is the model's own:
  ``f(d) = d^n / (d^n + d0^n)`` (0 at the goal, 1/2 at ``d0``, -> 1 far away; Ge & Cui's
  ``rho_g^n`` is its ``d << d0`` limit up to the constant ``d0^-n``); ``n >= 1``;
- ``U' = f(d) U_rep`` for every obstacle. Its minimum over the state is at the goal, where
  ``U' = 0`` and the attraction is 0 (both potentials are >= 0).

The force is the negative gradient, as each model defines it. Yin's (and Ge & Cui 2002's)
force is ``-(grad_q + grad_v + grad_a) U``; ``f`` does not depend on ``a``, so

    F' = -(grad_q + grad_v + grad_a)(f U) = f F_rep - U (grad_q f + grad_v f)

    grad_q f = f'(d) (q - q_g) / d,   grad_v f = f'(d) tau^2 (v - v_g) / d,
    f'(d) = n d^(n-1) d0^n / (d^n + d0^n)^2 = n r / (d (1 + r)^2),   r = (d / d0)^n.

The second term ``-U grad f`` points toward the goal (in position and in velocity): the
repulsion's strength, handed to the attraction. Khatib's force is ``-grad_q U`` only, so
there ``F' = f F_rep - U grad_q f`` (Ge & Cui 2000's own case with ``tau = 0``). With
Yin's implicit scheme the repulsion depends on ``a`` only through ``eta_3 g(a_ro)``
(:mod:`apf_mav.core.repulsion`); ``U(a)`` is then affine in ``a`` while the cases hold,
``U = U0 + w . a``, so ``F'(a) = f (c + J a) - (U0 + w . a) G`` with ``G = grad_q f +
grad_v f`` stays affine and the closed-form solve of :mod:`apf_mav.core.implicit` still
applies (``J' = f J - G w^T``).

The potentials multiplied are the ones the models' forces are the gradients of, with the
distance clamps of the forces (``min_distance_m``); Ge & Cui's "collision unavoidable"
braking force (no potential) is left unscaled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.baselines import (
    GeCuiParams,
    GeCuiRepulsionTerms,
    KhatibParams,
    KhatibRepulsionTerms,
)
from apf_mav.core.numerics import as_radius, as_vector, check_obstacle_inputs, relative
from apf_mav.core.reach_config import GoalScalingConfig
from apf_mav.core.repulsion import (
    RepulsionParams,
    RepulsionPrep,
    case_ramp,
    closing_acc,
    prepare_repulsion,
    repulsion_potential,
    repulsion_terms,
)

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class GoalFactor:
    """``f`` (in [0, 1)) and its gradients ``grad_q`` and ``grad_v`` (n,), at one state."""

    f: float
    grad_q: Array
    grad_v: Array

    @property
    def grad(self) -> Array:
        """``grad_q f + grad_v f`` (n,): what Yin's and Ge & Cui's forces subtract."""
        return self.grad_q + self.grad_v


def goal_factor(q: Array, v: Array, q_g: Array, v_g: Array,
                cfg: GoalScalingConfig) -> GoalFactor:
    """The factor of the module docstring at robot ``q``, ``v`` and goal ``q_g``, ``v_g``."""
    e_q, e_v = relative(q, q_g), relative(v, v_g)
    tau = cfg.velocity_time_s
    d = math.hypot(math.hypot(*e_q.tolist()), tau * math.hypot(*e_v.tolist()))
    if d == 0.0:
        zero = np.zeros_like(q)
        return GoalFactor(0.0, zero, zero.copy())
    n = cfg.exponent
    log_r = n * (math.log(d) - math.log(cfg.distance_m))
    if log_r > 0.0:                      # far: t = 1 / r, no overflow
        t = math.exp(-log_r)
        f, h = 1.0 / (1.0 + t), n * t / ((1.0 + t) * (1.0 + t))
    else:
        r = math.exp(log_r)
        f, h = r / (1.0 + r), n * r / ((1.0 + r) * (1.0 + r))
    k = h / (d * d)                      # f'(d) / d
    return GoalFactor(f, k * e_q, (k * tau * tau) * e_v)


# -- Yin 2009: the potential (19) and its a-dependence --------------------------------------


def yin_potential(prep: RepulsionPrep, a: Array) -> tuple[float, Array]:
    """``(U, dU/da)``: eq. (19) summed over the obstacles at acceleration ``a``, as the
    forces of :mod:`apf_mav.core.repulsion` are its gradient (``s (B0 + eta_3 g)``)."""
    p = prep.p
    g, dg, _ = case_ramp(closing_acc(prep, a), p.switch_width_a_m_s2)
    u = float(prep.s @ (prep.bracket0 + p.eta_3 * g))
    return u, p.eta_3 * ((prep.s * dg) @ prep.e_ro)


def yin_potential_affine(prep: RepulsionPrep, on: NDArray[np.bool_]) -> tuple[float, Array]:
    """``(U0, w)`` with ``U(a) = U0 + w . a``, the active obstacles ``on`` in case 1 (the
    ramp's upper flat part: ``g = a_ro - w_a / 2``), the others in case 2 (``g = 0``)."""
    p = prep.p
    u0 = float(prep.s @ prep.bracket0)
    idx = np.flatnonzero(on & prep.active)
    if idx.size == 0:
        return u0, np.zeros(prep.e_ro.shape[1])
    s, e = prep.s[idx], prep.e_ro[idx]
    off = np.einsum("ij,ij->i", e, prep.a_obs[idx]) + 0.5 * p.switch_width_a_m_s2
    return u0 - p.eta_3 * float(s @ off), p.eta_3 * (s @ e)


def scale_yin_total(total: Array, prep: RepulsionPrep, a: Array, gf: GoalFactor) -> Array:
    """``f F_rep(a) - U(a) G`` for Yin's superposed repulsion ``total`` at ``a``."""
    u, _ = yin_potential(prep, a)
    return gf.f * total - u * gf.grad


def scale_yin_jacobian(jac: Array, prep: RepulsionPrep, a: Array, gf: GoalFactor) -> Array:
    """``d/da (f F_rep - U G) = f J - G (dU/da)^T``."""
    _, du = yin_potential(prep, a)
    return gf.f * jac - np.outer(gf.grad, du)


def scale_yin_affine(jac: Array, c: Array, prep: RepulsionPrep, on: NDArray[np.bool_],
                     gf: GoalFactor) -> tuple[Array, Array]:
    """The affine form ``F_rep = c + J a`` scaled: ``(f J - G w^T, f c - U0 G)``."""
    u0, w = yin_potential_affine(prep, on)
    return gf.f * jac - np.outer(gf.grad, w), gf.f * c - u0 * gf.grad


# -- the baselines ----------------------------------------------------------------------------


def scale_ge_cui(rep: GeCuiRepulsionTerms, p: GeCuiParams, gf: GoalFactor) -> Array:
    """Ge & Cui 2002's superposed repulsion scaled: ``f F - U (grad_q f + grad_v f)`` over
    the obstacles with a potential, ``U = eta (1/(rho_s - rho_m) - 1/rho_0)``; the
    "collision unavoidable" braking rows (no potential) unscaled."""
    regular = rep.active & ~rep.unavoidable
    gap = np.maximum(rep.surface_dist_m - rep.braking_dist_m, p.min_distance_m)
    u = float(np.sum(np.where(regular, p.eta * (1.0 / gap - 1.0 / p.rho_0), 0.0)))
    rows = rep.f_rep1 + rep.f_rep2
    force = rows[regular].sum(axis=0)
    brake = rows[rep.unavoidable].sum(axis=0)
    return gf.f * force - u * gf.grad + brake


def scale_khatib(rep: KhatibRepulsionTerms, p: KhatibParams, gf: GoalFactor) -> Array:
    """Khatib's superposed repulsion (4) scaled: ``f F - U grad_q f`` (his force is the
    position gradient alone), ``U = eta/2 (1/rho - 1/rho_0)^2`` (3)."""
    rho = np.maximum(rep.surface_dist_m, p.min_distance_m)
    u = float(np.sum(np.where(rep.active, 0.5 * p.eta * (1.0 / rho - 1.0 / p.rho_0) ** 2,
                              0.0)))
    return gf.f * rep.total - u * gf.grad_q


# -- the checked public functions (Yin's repulsion, scaled) ---------------------------------


def scaled_repulsion(q: Array, v: Array, a: Array, q_obs: Array, v_obs: Array,
                     a_obs: Array, r_rob: float, p: RepulsionParams, q_g: Array, v_g: Array,
                     cfg: GoalScalingConfig,
                     inside: NDArray[np.bool_] | None = None) -> Array:
    """Yin's superposed repulsion (19)-(33) with the goal factor: ``f F_rep - U G`` (n,).

    Arguments as :func:`apf_mav.core.repulsion.repulsion`, plus the goal's position and
    velocity ``q_g``, ``v_g`` (n,) and the ``[planner.goal_scaling]`` settings.
    """
    q, v, a, q_obs, v_obs, a_obs = check_obstacle_inputs(q, v, a, q_obs, v_obs, a_obs)
    n = q.shape[0]
    gf = goal_factor(q, v, as_vector(q_g, "q_g", n), as_vector(v_g, "v_g", n), cfg)
    prep = prepare_repulsion(q, v, q_obs, v_obs, a_obs, as_radius(r_rob, "r_rob"), p, inside)
    return scale_yin_total(repulsion_terms(prep, a).total, prep, a, gf)


def scaled_repulsion_potential(q: Array, v: Array, a: Array, q_obs: Array, v_obs: Array,
                               a_obs: Array, r_rob: float, p: RepulsionParams, q_g: Array,
                               v_g: Array, cfg: GoalScalingConfig,
                               inside: NDArray[np.bool_] | None = None) -> float:
    """``f(d) U_rep``, eq. (19) summed over the obstacles times the goal factor."""
    q = as_vector(q, "q")
    n = q.shape[0]
    gf = goal_factor(q, as_vector(v, "v", n), as_vector(q_g, "q_g", n),
                     as_vector(v_g, "v_g", n), cfg)
    u = repulsion_potential(q, v, a, q_obs, v_obs, a_obs, r_rob, p, inside)
    return gf.f * float(np.sum(u))
