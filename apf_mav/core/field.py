"""Yin, Yin & Lin (2009) acceleration-aware potential field: potentials and forces.

The attraction (eqs. (8), (15)-(18)) is here; the repulsion (eqs. (19)-(33)) is in
``apf_mav.core.repulsion`` and re-exported here, the shared numerics in
``apf_mav.core.numerics``. The public functions check their inputs (shape, finiteness);
the planner checks once and calls the trusted ``attraction_unchecked`` and
``apf_mav.core.repulsion.prepare_repulsion`` / ``repulsion_terms``.

Pure numpy, n-dimensional (2-D and 3-D), vectorised over obstacles. Equation numbers are
the paper's (see ``shared/paper/EQUATIONS.md``). Units: SI (m, m/s, m/s^2); "force" is
the paper's virtual force (N for a robot of mass ``m_r`` kg, acceleration = force / m_r).

Safety contract: every force returned here is finite for any finite input.

- Relative vectors (``q - q_g``, ``v - v_obs``, ...) are formed without overflow and their
  norm is clipped to ``MAX_RELATIVE`` (1e100) keeping the direction; below that they are
  exact, so clipping never acts on physical states.
- Every force term's magnitude is capped at the parameter set's ``max_force`` (default
  ``DEFAULT_MAX_FORCE`` = 1e9); the sums of capped terms are finite.
- Parameters are range-checked (``GAIN_RANGE`` etc. in ``numerics``: gains in [1e-12, 1e12],
  exponents in [1e-6, 100], distances in [1e-9, 1e9]) so that no intermediate product of a
  gain, a clamped distance and a clipped vector can be ``0 * inf``; with parameters in
  range, any finite state (positions, velocities, accelerations, radii) gives finite forces.
- Attraction with an exponent ``<= 1`` is not differentiable at zero relative vector (the
  paper's remark after eq. (14)): the force is exactly 0 there and, inside the
  regularisation radius ``reg_radius`` (default 1e-6 in the vector's units), its
  magnitude ramps linearly from 0 to the true value at ``reg_radius``
  (``alpha * exp * reg^(exp-1) * r / reg``). So it is continuous and bounded; outside that
  radius it is exactly eq. (16)-(18). For exponent ``> 1`` the limit at zero is 0 and no
  regularisation is used (for ``1 < exp < 2`` the force is continuous but its slope is not
  bounded at zero).
- Repulsion: the surface distance ``rho_obs - R_rob`` is clamped below at
  ``min_distance_m`` (default 1e-3 m) where it divides (touching, or overlapping: the
  distance is 0 or negative), and so is ``rho_obs = ||q - q_obs||`` in (31)'s
  ``1/||q - q_obs||``. When ``q == q_obs`` exactly the direction to the obstacle is
  undefined: ``e_ro`` is then taken along the relative velocity ``v - v_obs`` (the obstacle
  is assumed to lie ahead of the closing motion, so the force brakes it), or along +x when
  that is zero too (then ``v_ro = 0`` and the repulsion is inactive, as eq. (19) says for
  ``v_ro <= 0``).

Sign conventions (checked against ``-grad U`` by central finite differences in the tests):
``e_ro`` is the unit vector from the robot centre toward the obstacle point ``q_obs``,
``e_or = -e_ro``; ``v_ro = (v - v_obs)^T e_ro > 0`` means closing. The paper's printed
(31)-(33) agree with ``-grad U`` of (19) when ``q_obs`` is held fixed (as the paper does):
no sign discrepancy was found. Note that the closest point moves with ``q``: for a sphere
the exact gradient of ``v_ro`` has ``1/||q - centre||`` in place of (28)'s
``1/||q - q_obs||``, and for a polygon edge (constant normal) it is zero; F_rep_q2 and
F_rep_q3 follow the paper's fixed-point form. F_rep_q1 is exact either way.
"""

from __future__ import annotations

from dataclasses import dataclass

from apf_mav.core.numerics import (
    DEFAULT_MAX_FORCE,
    DEFAULT_REG_RADIUS,
    EXPONENT_RANGE,
    GAIN_RANGE,
    MAX_FORCE_RANGE,
    REG_RADIUS_RANGE,
    Array,
    as_radius,
    as_rows,
    as_vector,
    check_range,
    norm_rows,
    power_force,
    power_potential,
    relative,
    unit_rows,
)
from apf_mav.core.repulsion import (
    ObstacleFrame,
    RepulsionParams,
    RepulsionTerms,
    obstacle_frame,
    repulsion,
    repulsion_potential,
)

__all__ = [
    "DEFAULT_MAX_FORCE",
    "DEFAULT_REG_RADIUS",
    "AttractionParams",
    "AttractionTerms",
    "ObstacleFrame",
    "RepulsionParams",
    "RepulsionTerms",
    "as_radius",
    "as_rows",
    "as_vector",
    "attraction",
    "attraction_potential",
    "attraction_unchecked",
    "norm_rows",
    "obstacle_frame",
    "relative",
    "repulsion",
    "repulsion_potential",
    "unit_rows",
]


@dataclass(frozen=True, slots=True)
class AttractionParams:
    """Gains and exponents of eq. (8).

    Attributes
    ----------
    alpha_q, alpha_v, alpha_a : float
        Gains on relative position, velocity and acceleration (> 0).
    i, j, k : float
        Exponents on the relative position, velocity and acceleration norms (> 0).
    reg_radius : float
        Regularisation radius for exponents <= 1 (see the module docstring).
    max_force : float
        Cap on each term's magnitude.
    """

    alpha_q: float
    alpha_v: float
    alpha_a: float
    i: float
    j: float
    k: float
    reg_radius: float = DEFAULT_REG_RADIUS
    max_force: float = DEFAULT_MAX_FORCE

    def __post_init__(self) -> None:
        check_range(self, ("alpha_q", "alpha_v", "alpha_a"), GAIN_RANGE)
        check_range(self, ("i", "j", "k"), EXPONENT_RANGE)
        check_range(self, ("reg_radius",), REG_RADIUS_RANGE)
        check_range(self, ("max_force",), MAX_FORCE_RANGE)


@dataclass(frozen=True, slots=True)
class AttractionTerms:
    """Eqs. (15)-(18): the three attractive terms and their sum, each shape (n,)."""

    f_q: Array
    f_v: Array
    f_a: Array
    total: Array


# ---------------------------------------------------------------------------------------
# attraction, eqs. (8), (15)-(18)


def attraction(q: Array, v: Array, a: Array, q_g: Array, v_g: Array, a_g: Array,
               p: AttractionParams) -> AttractionTerms:
    """Attractive force of eqs. (15)-(18).

    Parameters
    ----------
    q, v, a : array (n,)
        Robot position (m), velocity (m/s), acceleration (m/s^2).
    q_g, v_g, a_g : array (n,)
        Goal position, velocity, acceleration, same frame.
    p : AttractionParams

    Returns
    -------
    AttractionTerms
        ``f_q`` (16) toward the goal's position, ``f_v`` (17) along ``v_g - v``,
        ``f_a`` (18) along ``a_g - a``, and their sum (15). Finite for finite input.
    """
    q = as_vector(q, "q")
    n = q.shape[0]
    v, a = as_vector(v, "v", n), as_vector(a, "a", n)
    q_g, v_g, a_g = as_vector(q_g, "q_g", n), as_vector(v_g, "v_g", n), as_vector(a_g, "a_g", n)
    return attraction_unchecked(q, v, a, q_g, v_g, a_g, p)


def attraction_unchecked(q: Array, v: Array, a: Array, q_g: Array, v_g: Array, a_g: Array,
                     p: AttractionParams) -> AttractionTerms:
    """:func:`attraction` for trusted inputs: finite float arrays of one shape (n,)."""
    # (16) F_att_q = alpha_q i ||q - q_g||^(i-1) e_qrg
    f_q = power_force(relative(q, q_g), p.alpha_q, p.i, p.reg_radius, p.max_force)
    # (17) F_att_v = alpha_v j ||v - v_g||^(j-1) e_vrg
    f_v = power_force(relative(v, v_g), p.alpha_v, p.j, p.reg_radius, p.max_force)
    # (18) F_att_a = alpha_a k ||a - a_g||^(k-1) e_arg
    f_a = power_force(relative(a, a_g), p.alpha_a, p.k, p.reg_radius, p.max_force)
    return AttractionTerms(f_q=f_q, f_v=f_v, f_a=f_a, total=f_q + f_v + f_a)  # (15)


def attraction_potential(q: Array, v: Array, a: Array, q_g: Array, v_g: Array, a_g: Array,
                         p: AttractionParams) -> float:
    """Eq. (8): ``alpha_q ||q-q_g||^i + alpha_v ||v-v_g||^j + alpha_a ||a-a_g||^k``.

    The paper's potential, unregularised (the force departs from ``-grad`` of it only
    inside ``reg_radius`` for exponents <= 1).
    """
    q = as_vector(q, "q")
    n = q.shape[0]
    return (power_potential(relative(q, as_vector(q_g, "q_g", n)), p.alpha_q, p.i)
            + power_potential(relative(as_vector(v, "v", n), as_vector(v_g, "v_g", n)),
                              p.alpha_v, p.j)
            + power_potential(relative(as_vector(a, "a", n), as_vector(a_g, "a_g", n)),
                              p.alpha_a, p.k))

