"""Yin, Yin & Lin (2009) acceleration-aware potential field: potentials and forces.

Pure numpy, n-dimensional (2-D and 3-D), vectorised over obstacles. Equation numbers are
the paper's (see ``shared/paper/EQUATIONS.md``). Units: SI (m, m/s, m/s^2); "force" is
the paper's virtual force (N for a robot of mass ``m_r`` kg, acceleration = force / m_r).

Safety contract: every force returned here is finite for any finite input.

- Relative vectors (``q - q_g``, ``v - v_obs``, ...) are formed without overflow and their
  norm is clipped to ``MAX_RELATIVE`` (1e100) keeping the direction; below that they are
  exact, so clipping never acts on physical states.
- Every force term's magnitude is capped at the parameter set's ``max_force`` (default
  ``DEFAULT_MAX_FORCE`` = 1e9); the sums of capped terms are finite.
- Parameters are range-checked (``GAIN_RANGE`` etc. below: gains in [1e-12, 1e12],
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

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Relative vectors longer than this (in their own units) are shortened to it.
MAX_RELATIVE = 1e100
#: Default cap on the magnitude of every individual force term.
DEFAULT_MAX_FORCE = 1e9
#: Default attraction regularisation radius for exponents <= 1.
DEFAULT_REG_RADIUS = 1e-6
#: Default lower clamp of distances where they divide in the repulsion.
DEFAULT_MIN_DISTANCE_M = 1e-3


#: Accepted ranges of the parameters (inclusive). Bounded so that no intermediate
#: product of a gain, a clamped distance and a clipped relative vector can be 0 * inf.
GAIN_RANGE = (1e-12, 1e12)
EXPONENT_RANGE = (1e-6, 100.0)
DISTANCE_RANGE = (1e-9, 1e9)
MIN_DISTANCE_RANGE = (1e-12, 1.0)
REG_RADIUS_RANGE = (1e-15, 1.0)
MAX_FORCE_RANGE = (1e-9, 1e15)


def check_range(owner: object, names: tuple[str, ...], bounds: tuple[float, float]) -> None:
    """ValueError naming ``type(owner).name`` unless each is a finite number in bounds."""
    lo, hi = bounds
    for name in names:
        value = getattr(owner, name)
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and lo <= value <= hi):
            raise ValueError(
                f"{type(owner).__name__}.{name} must be a finite number in [{lo:g}, {hi:g}], "
                f"got {value!r}"
            )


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
class RepulsionParams:
    """Gains and influence distance of eq. (19).

    Attributes
    ----------
    eta_1, eta_2, eta_3 : float
        Gains on the inverse surface distance, the closing speed and the closing
        acceleration (> 0).
    rho_0 : float
        Influence distance, m, measured from the robot's surface (``rho_obs - R_rob``).
    min_distance_m : float
        Lower clamp of distances where they divide (see the module docstring).
    max_force : float
        Cap on each term's magnitude.
    """

    eta_1: float
    eta_2: float
    eta_3: float
    rho_0: float
    min_distance_m: float = DEFAULT_MIN_DISTANCE_M
    max_force: float = DEFAULT_MAX_FORCE

    def __post_init__(self) -> None:
        check_range(self, ("eta_1", "eta_2", "eta_3"), GAIN_RANGE)
        check_range(self, ("rho_0",), DISTANCE_RANGE)
        check_range(self, ("min_distance_m",), MIN_DISTANCE_RANGE)
        check_range(self, ("max_force",), MAX_FORCE_RANGE)


@dataclass(frozen=True, slots=True)
class AttractionTerms:
    """Eqs. (15)-(18): the three attractive terms and their sum, each shape (n,)."""

    f_q: Array
    f_v: Array
    f_a: Array
    total: Array


@dataclass(frozen=True, slots=True)
class RepulsionTerms:
    """Eqs. (30)-(33) per obstacle (rows, shape (m, n)) and superposed (``total``, (n,)).

    ``case`` (m,) is eq. (19)'s case: 1 (closing, ``a_ro > 0``), 2 (closing, ``a_ro <= 0``)
    or 3 (inactive: out of range or receding). ``active`` is ``case != 3``.
    ``surface_dist_m`` (m,) is the unclamped ``rho_obs - R_rob`` (negative when
    overlapping), ``v_ro`` and ``a_ro`` (m,) the closing speed and acceleration.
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


# ---------------------------------------------------------------------------------------
# numerics shared with baselines.py


def as_vector(x: object, name: str, n: int | None = None) -> Array:
    """``x`` as a float64 array of shape (n,); ValueError naming ``name`` otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] == 0 or (n is not None and arr.shape[0] != n):
        want = f"({n},)" if n is not None else "(n,)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def as_rows(x: object, name: str, n: int, m: int | None = None) -> Array:
    """``x`` as a float64 array of shape (m, n); ValueError naming ``name`` otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, n)
    if arr.ndim != 2 or arr.shape[1] != n or (m is not None and arr.shape[0] != m):
        want = f"({m if m is not None else 'm'}, {n})"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def as_radius(x: object, name: str) -> float:
    """A finite float >= 0 (a radius), ValueError naming ``name`` otherwise."""
    r = float(x)  # type: ignore[arg-type]
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"{name} must be a finite number >= 0, got {x!r}")
    return r


def relative(a: Array, b: Array) -> Array:
    """``a - b`` along the last axis, its norm clipped to ``MAX_RELATIVE``.

    Exact whenever the true norm is at most ``MAX_RELATIVE``; never overflows for finite
    inputs (the long case is formed from halves, which cannot overflow).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.subtract(a, b)
        if d.ndim == 1:  # fast path for one vector (the attraction's hot path)
            r = math.hypot(*d.tolist())
            if r <= MAX_RELATIVE:  # False for inf
                return d
        n = np.linalg.norm(d, axis=-1, keepdims=True)
    ok = np.isfinite(n) & (n <= MAX_RELATIVE)
    if np.all(ok):
        return d
    half = 0.5 * np.asarray(a) - 0.5 * np.asarray(b)
    scale = np.max(np.abs(half), axis=-1, keepdims=True)
    u = half / np.where(scale > 0.0, scale, 1.0)
    un = np.linalg.norm(u, axis=-1, keepdims=True)
    u = u / np.where(un > 0.0, un, 1.0)
    return np.where(ok, np.where(np.isfinite(d), d, 0.0), u * MAX_RELATIVE)


def norm_rows(d: Array) -> Array:
    """Euclidean norm along the last axis, scaled so that tiny vectors do not underflow."""
    d = np.asarray(d, dtype=np.float64)
    scale = np.max(np.abs(d), axis=-1, keepdims=True)
    safe = np.where(scale > 0.0, scale, 1.0)
    return np.asarray((scale * np.linalg.norm(d / safe, axis=-1, keepdims=True))[..., 0])


def unit_rows(d: Array, r: Array) -> Array:
    """``d / r`` row-wise, 0 where ``r == 0``."""
    rr = np.asarray(r)[..., None]
    return np.where(rr > 0.0, d / np.where(rr > 0.0, rr, 1.0), 0.0)


def cap(mag: Array | float, max_force: float) -> Array:
    """Magnitudes capped at ``max_force`` (inf becomes ``max_force``; NaN never arises)."""
    return np.minimum(np.asarray(mag, dtype=np.float64), max_force)


def power_force(d: Array, alpha: float, exponent: float, reg_radius: float,
                max_force: float) -> Array:
    """``-grad_x (alpha ||d||^exponent)`` for ``d = x - x_goal``, shape (n,).

    Eqs. (16)-(18): ``alpha * exponent * ||d||^(exponent-1)`` along ``-d``; 0 at ``d = 0``;
    linear ramp inside ``reg_radius`` when ``exponent <= 1``; magnitude capped.
    """
    r = math.hypot(*d.tolist())  # scaled internally: no overflow or underflow
    if r == 0.0:
        return np.zeros_like(d)
    log_mag = math.log(alpha) + math.log(exponent)
    if exponent <= 1.0 and r < reg_radius:
        log_mag += (exponent - 1.0) * math.log(reg_radius) + math.log(r) - math.log(reg_radius)
    else:
        log_mag += (exponent - 1.0) * math.log(r)
    mag = math.exp(min(log_mag, math.log(max_force)))
    return -mag * (d / r)


def power_potential(d: Array, alpha: float, exponent: float) -> float:
    """``alpha ||d||^exponent`` (unregularised; may be inf for huge arguments)."""
    r = float(norm_rows(d))
    if r == 0.0:
        return 0.0
    with np.errstate(over="ignore"):
        return float(alpha * np.power(r, exponent))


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


# ---------------------------------------------------------------------------------------
# repulsion, eqs. (19)-(33)


@dataclass(frozen=True, slots=True)
class ObstacleFrame:
    """Per-obstacle relative kinematics shared by Yin's and the baselines' repulsions.

    ``e_ro`` (m, n) unit vectors robot -> obstacle point; ``rho`` (m,) centre distance
    ``||q - q_obs||`` (unclamped); ``surface`` (m,) ``rho - R_rob`` (negative when
    overlapping or when the robot centre is inside); ``dv``, ``da`` (m, n) relative
    velocity and acceleration; ``v_ro``, ``a_ro`` (m,) their components along ``e_ro``
    (20)-(21); ``v_perp``, ``a_perp`` (m, n) the perpendicular parts (26)-(27).
    """

    e_ro: Array
    rho: Array
    surface: Array
    dv: Array
    da: Array
    v_ro: Array
    a_ro: Array
    v_perp: Array
    a_perp: Array


def obstacle_frame(q: Array, v: Array, a: Array, q_obs: Array, v_obs: Array, a_obs: Array,
                   r_rob: float, inside: NDArray[np.bool_] | None = None) -> ObstacleFrame:
    """Relative kinematics of the robot to each obstacle point; see ``ObstacleFrame``.

    ``inside`` (m,) marks obstacles whose interior holds the robot centre (``q_obs`` is then
    the nearest boundary point, the way out): ``e_ro`` is flipped to point from ``q_obs``
    to ``q`` so that ``e_or`` pushes toward the way out, and the surface distance is
    ``-rho - R_rob``.
    """
    w = relative(q_obs, q[None, :])                      # q_obs - q
    dv = relative(v[None, :], v_obs)                     # v - v_obs
    da = relative(a[None, :], a_obs)                     # a - a_obs
    rho = norm_rows(w)
    e_ro = unit_rows(w, rho)
    # q exactly on q_obs: take e_ro along the closing motion, else +x.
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
    a_ro = np.einsum("ij,ij->i", da, e_ro)                # (21)
    v_perp = dv - v_ro[:, None] * e_ro                    # (26)
    a_perp = da - a_ro[:, None] * e_ro                    # (27)
    return ObstacleFrame(e_ro=e_ro, rho=rho, surface=surface, dv=dv, da=da, v_ro=v_ro,
                         a_ro=a_ro, v_perp=v_perp, a_perp=a_perp)


def check_obstacle_inputs(q: object, v: object, a: object, q_obs: object, v_obs: object,
                           a_obs: object) -> tuple[Array, ...]:
    qq = as_vector(q, "q")
    n = qq.shape[0]
    qo = as_rows(q_obs, "q_obs", n)
    m = qo.shape[0]
    return (qq, as_vector(v, "v", n), as_vector(a, "a", n), qo,
            as_rows(v_obs, "v_obs", n, m), as_rows(a_obs, "a_obs", n, m))


def scaled_rows(mag: Array, direction: Array, max_force: float) -> Array:
    """Rows ``cap(mag) * direction`` (direction rows are unit or zero)."""
    return cap(mag, max_force)[:, None] * direction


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
        Finite for any finite input (see the module docstring for the clamps).
    """
    q, v, a, q_obs, v_obs, a_obs = check_obstacle_inputs(q, v, a, q_obs, v_obs, a_obs)
    fr = obstacle_frame(q, v, a, q_obs, v_obs, a_obs, as_radius(r_rob, "r_rob"), inside)
    active = (fr.surface <= p.rho_0) & (fr.v_ro > 0.0)    # (19) cases 1-2
    case1 = active & (fr.a_ro > 0.0)
    case = np.where(case1, 1, np.where(active, 2, 3)).astype(np.int64)
    e_or = -fr.e_ro
    s = np.maximum(fr.surface, p.min_distance_m)
    rho = np.maximum(fr.rho, p.min_distance_m)
    with np.errstate(over="ignore"):
        # (31) F_rep_q1 = eta_1 / (rho_obs - R_rob)^2 e_or
        f_q1 = scaled_rows(p.eta_1 / s / s, e_or, p.max_force)
        # (31) F_rep_q2 = eta_2 v_ro_perp e_ro_perp / ||q - q_obs||   (= -eta_2 grad_q v_ro, (28))
        vpn = norm_rows(fr.v_perp)
        f_q2 = scaled_rows(p.eta_2 * vpn / rho, unit_rows(fr.v_perp, vpn), p.max_force)
        # (31) F_rep_q3 = eta_3 a_ro_perp e_ro_perp / ||q - q_obs||   (= -eta_3 grad_q a_ro, (29))
        apn = norm_rows(fr.a_perp)
        f_q3 = scaled_rows(p.eta_3 * apn / rho, unit_rows(fr.a_perp, apn), p.max_force)
    f_v = min(p.eta_2, p.max_force) * e_or                 # (32) F_rep_v = eta_2 e_or
    f_a = min(p.eta_3, p.max_force) * e_or                 # (33) F_rep_a = eta_3 e_or
    act, c1 = active[:, None], case1[:, None]
    f_q1, f_q2, f_v = (np.where(act, f, 0.0) for f in (f_q1, f_q2, f_v))
    f_q3, f_a = (np.where(c1, f, 0.0) for f in (f_q3, f_a))
    total = (f_q1 + f_q2 + f_q3 + f_v + f_a).sum(axis=0)  # (30) + superposition
    return RepulsionTerms(f_q1=f_q1, f_q2=f_q2, f_q3=f_q3, f_v=f_v, f_a=f_a, case=case,
                          active=active, surface_dist_m=fr.surface, v_ro=fr.v_ro,
                          a_ro=fr.a_ro, total=total)


def repulsion_potential(q: Array, v: Array, a: Array, q_obs: Array, v_obs: Array,
                        a_obs: Array, r_rob: float, p: RepulsionParams,
                        inside: NDArray[np.bool_] | None = None) -> Array:
    """Eq. (19) per obstacle, shape (m,).

    ``q_obs`` is held fixed (as in the paper's derivation). The surface distance is clamped
    at ``min_distance_m`` as in ``repulsion`` so the value is finite when touching.
    """
    q, v, a, q_obs, v_obs, a_obs = check_obstacle_inputs(q, v, a, q_obs, v_obs, a_obs)
    fr = obstacle_frame(q, v, a, q_obs, v_obs, a_obs, as_radius(r_rob, "r_rob"), inside)
    active = (fr.surface <= p.rho_0) & (fr.v_ro > 0.0)
    s = np.maximum(fr.surface, p.min_distance_m)
    u = p.eta_1 * (1.0 / s - 1.0 / p.rho_0) + p.eta_2 * fr.v_ro
    u = u + np.where(fr.a_ro > 0.0, p.eta_3 * fr.a_ro, 0.0)
    return np.where(active, u, 0.0)
