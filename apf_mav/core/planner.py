"""The planner step: robot, goal and obstacles in, a limited velocity setpoint out.

One :meth:`Planner.step` per moving interval ``dt`` (Yin et al. 2009, section 3: "the
robot moves in every moving interval according to each velocity the algorithm gives"):

1. the obstacles' closest boundary points (:mod:`apf_mav.core.geometry`); the boundary
   point moves with the obstacle's velocity and acceleration (rotation ignored,
   assumption 3);
2. the section 2.4 monitor (:mod:`apf_mav.core.local_minimum`) may swap the goal for a
   detour point (``mode`` 'escape');
3. the robot acceleration ``a`` the field sees and the force ``F``, by the configured
   ``acceleration_scheme``:

   - ``explicit`` (the paper's Fig. 1): ``a = F_last / m`` (eq. 5), then ``F = F(a)``;
   - ``implicit``: ``a`` solves ``m a = F(a)`` within the tick (closed form without an
     active repulsion, Newton's method otherwise), ``F = m a``. The explicit scheme's
     acceleration feedback has gain ``-dF/da / m`` (``2 alpha_a / m`` for ``k = 2``) and
     diverges when that reaches 1; the implicit one has no such limit;
4. the setpoint: ``acc_cmd = F / m`` limited to ``max_accel_m_s2``,
   ``vel_cmd = v + acc_cmd dt`` limited to ``max_speed_m_s``; ``acc_cmd`` is the
   feed-forward consistent with ``vel_cmd`` (``(vel_cmd - v) / dt``).

The acceleration remembered for eq. (5) is the commanded (limited) one: equal to the
paper's ``F_last / m`` while the limits are not reached, and the robot's true acceleration
over the interval when they are.

Safety contract: every output is finite and within the limits; a non-finite or misshapen
input raises :class:`PlannerError` (a ``ValueError``) and leaves the planner unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from apf_mav.core import geometry
from apf_mav.core.baselines import (
    GeCuiParams,
    KhatibParams,
    ge_cui_attraction,
    ge_cui_repulsion,
    khatib_attraction,
    khatib_repulsion,
)
from apf_mav.core.field import AttractionParams, RepulsionParams, attraction, repulsion
from apf_mav.core.local_minimum import LocalMinimumMonitor, ObstacleView
from apf_mav.core.params import PlannerConfig

__all__ = [
    "Obstacles",
    "PlanStep",
    "Planner",
    "PlannerError",
    "RobotState",
    "TargetState",
]


ForceOf = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


class PlannerError(ValueError):
    """An input the planner cannot use (non-finite, wrong shape); the caller brakes."""


def _vec(name: str, value: object, n: int) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (n,):
        raise PlannerError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlannerError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, slots=True)
class RobotState:
    """The robot's position (m) and velocity (m/s), shape (n,), local NED."""

    pos: np.ndarray
    vel: np.ndarray


@dataclass(frozen=True, slots=True)
class TargetState:
    """The goal's position (m), velocity (m/s) and acceleration (m/s^2), shape (n,)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


@dataclass(frozen=True, slots=True)
class Obstacles:
    """Obstacles' reference points and shapes, vectorised over m obstacles.

    ``pos``, ``vel``, ``acc``: (m, n) metres, m/s, m/s^2 of the reference point (the
    centre of a sphere, the origin of a polygon's vertices); ``radius_m``: (m,) sphere
    radius (0 = a point; ignored where a polygon is given); ``polygons``: ``None`` or a
    tuple of m entries, each ``None`` (a sphere) or a (v, 2) array of convex vertices in
    x-y relative to ``pos`` (a vertical prism in 3-D); ``ids``: optional names.
    """

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    radius_m: np.ndarray
    polygons: tuple[np.ndarray | None, ...] | None = None
    ids: tuple[str, ...] = ()

    @classmethod
    def empty(cls, n: int) -> Obstacles:
        z = np.zeros((0, n))
        return cls(z, z.copy(), z.copy(), np.zeros(0))

    def __len__(self) -> int:
        return int(np.shape(self.radius_m)[0])


@dataclass(frozen=True, slots=True)
class PlanStep:
    """One tick's output. Always finite; ``|vel_cmd| <= max_speed``, ``|acc_cmd| <= max_accel``.

    ``vel_cmd_m_s`` (n,): velocity setpoint for the next interval; ``acc_cmd_m_s2`` (n,):
    its acceleration feed-forward; ``force`` (n,): the total virtual force (eq. 7) behind
    them; ``robot_acc_m_s2`` (n,): the robot acceleration the field used (eq. 5 or the
    implicit solution); ``repulsing``: obstacles whose repulsion is active;
    ``min_clearance_m``: smallest surface-to-surface distance robot-obstacle (``inf``
    without obstacles, negative when overlapping); ``mode``: 'field', 'waiting' or
    'escape' (section 2.4); ``converged``: False when the implicit solve did not converge
    (the best iterate is used; explicit steps are always True); ``active`` (m,) bool:
    which obstacles repulse (an addition to the INTERFACES.md fields, same order as the
    input obstacles).
    """

    vel_cmd_m_s: np.ndarray
    acc_cmd_m_s2: np.ndarray
    force: np.ndarray
    robot_acc_m_s2: np.ndarray
    repulsing: int
    min_clearance_m: float
    mode: str
    converged: bool
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


@dataclass(frozen=True, slots=True)
class _Boundary:
    """Closest boundary points (m, n), signed surface clearances (m,) and whether the
    robot centre is inside each obstacle (m,) this tick."""

    points: np.ndarray
    clearance_m: np.ndarray
    inside: np.ndarray


def _clip_norm(x: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(x))
    if norm > limit:
        return x * (limit / norm)
    return x


class Planner:
    """The stateful planner: remembers the last commanded acceleration (eq. 5).

    Parameters
    ----------
    config : PlannerConfig
        Field, scheme, limits and local-minimum settings.
    ndim : int
        2 (x, y) or 3 (x, y, z), local NED metres.
    """

    def __init__(self, config: PlannerConfig, ndim: int) -> None:
        if ndim not in (2, 3):
            raise ValueError(f"ndim must be 2 or 3, got {ndim}")
        self.config = config
        self.ndim = ndim
        self._att = AttractionParams(config.alpha_q, config.alpha_v, config.alpha_a,
                                     config.i, config.j, config.k)
        self._rep = RepulsionParams(config.eta_1, config.eta_2, config.eta_3, config.rho_0)
        self._khatib = KhatibParams(xi=config.khatib_xi, eta=config.khatib_eta,
                                    rho_0=config.khatib_rho_0)
        self._gecui = GeCuiParams(alpha_p=config.gecui_alpha_p, alpha_v=config.gecui_alpha_v,
                                  m=config.gecui_m, n=config.gecui_n, eta=config.gecui_eta,
                                  rho_0=config.gecui_rho_0, a_max=config.gecui_a_max)
        self._monitor = LocalMinimumMonitor(config, ndim, self.influence_range_m)
        self._acc = np.zeros(ndim)

    @property
    def influence_range_m(self) -> float:
        """rho_0 of the selected field (surface-to-surface metres)."""
        c = self.config
        return {"yin2009": c.rho_0, "khatib1986": c.khatib_rho_0,
                "ge_cui2002": c.gecui_rho_0}[c.name]

    def reset(self) -> None:
        """Forget the remembered acceleration and the local-minimum state."""
        self._acc = np.zeros(self.ndim)
        self._monitor.reset()

    def step(self, robot: RobotState, goal: TargetState, obstacles: Obstacles,
             t: float, dt: float) -> PlanStep:
        """Plan the next interval of length ``dt`` seconds at time ``t`` seconds.

        Raises
        ------
        PlannerError
            On a non-finite or misshapen input; the planner's state is then unchanged.
        """
        q, v, target, obs = self._validated(robot, goal, obstacles, t, dt)
        bnd = self._boundary(q, obs)
        view = ObstacleView(obs.pos, obs.vel, obs.acc, _bounding_radius(obs), bnd.clearance_m)
        guidance = self._monitor.update(t, q, target, view)
        a, force, active, converged = self._solve(q, v, guidance.target, obs, bnd)
        c = self.config
        acc_cmd = _clip_norm(force / c.mass, c.max_accel_m_s2)
        vel_cmd = _clip_norm(v + acc_cmd * dt, c.max_speed_m_s)
        acc_cmd = _clip_norm((vel_cmd - v) / dt, c.max_accel_m_s2)
        if not (np.all(np.isfinite(vel_cmd)) and np.all(np.isfinite(acc_cmd))
                and np.all(np.isfinite(force))):
            raise PlannerError("the field produced a non-finite force; inputs were "
                               f"q={q.tolist()}, v={v.tolist()}")
        self._acc = acc_cmd
        min_clear = float(np.min(bnd.clearance_m)) if len(obs) else math.inf
        return PlanStep(vel_cmd_m_s=vel_cmd, acc_cmd_m_s2=acc_cmd, force=force,
                        robot_acc_m_s2=a, repulsing=int(np.count_nonzero(active)),
                        min_clearance_m=min_clear, mode=guidance.mode, converged=converged,
                        active=active)

    # -- inputs and geometry -------------------------------------------------------------

    def _validated(self, robot: RobotState, goal: TargetState, obstacles: Obstacles,
                   t: float, dt: float) -> tuple[np.ndarray, np.ndarray, TargetState, Obstacles]:
        n = self.ndim
        if not (math.isfinite(t) and math.isfinite(dt) and dt > 0.0):
            raise PlannerError(f"t and dt must be finite and dt > 0, got t={t}, dt={dt}")
        q = _vec("robot.pos", robot.pos, n)
        v = _vec("robot.vel", robot.vel, n)
        target = TargetState(_vec("goal.pos", goal.pos, n), _vec("goal.vel", goal.vel, n),
                             _vec("goal.acc", goal.acc, n))
        return q, v, target, _validated_obstacles(obstacles, n)

    def _boundary(self, q: np.ndarray, obs: Obstacles) -> _Boundary:
        m = len(obs)
        r_rob = self.config.robot_radius_m
        if m == 0:
            return _Boundary(np.zeros((0, self.ndim)), np.zeros(0), np.zeros(0, bool))
        points, center_dist = geometry.closest_point_sphere(q, obs.pos, obs.radius_m)
        points = np.array(points, dtype=float)
        center_dist = np.asarray(center_dist, float)
        clearance = center_dist - obs.radius_m - r_rob
        inside = center_dist < obs.radius_m
        if obs.polygons is not None:
            for idx, verts in enumerate(obs.polygons):
                if verts is None:
                    continue
                closest = geometry.closest_point_polygon(q, obs.pos[idx], verts)
                points[idx] = closest.point
                clearance[idx] = closest.signed_dist_m - r_rob
                inside[idx] = closest.inside
        return _Boundary(points, clearance, inside)

    # -- the field and the acceleration scheme ---------------------------------------------

    def _forces(self, q: np.ndarray, v: np.ndarray, target: TargetState, obs: Obstacles,
                bnd: _Boundary) -> ForceOf:
        """F(a) -> (total force (n,), active (m,), case 1 of (19) (m,)) at this state."""
        c, r_rob = self.config, self.config.robot_radius_m
        m = len(obs)
        if c.name != "yin2009":
            total, act = self._baseline_force(q, v, target, obs, bnd)
            return lambda a: (total, act, np.zeros(m, bool))

        def yin(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            f = attraction(q, v, a, target.pos, target.vel, target.acc, self._att).total
            if m == 0:
                return np.asarray(f, float), np.zeros(0, bool), np.zeros(0, bool)
            rep = repulsion(q, v, a, bnd.points, obs.vel, obs.acc, r_rob, self._rep, bnd.inside)
            return (np.asarray(f + rep.total, float), np.asarray(rep.active, bool),
                    np.asarray(rep.case) == 1)

        return yin

    def _baseline_force(self, q: np.ndarray, v: np.ndarray, target: TargetState,
                        obs: Obstacles, bnd: _Boundary) -> tuple[np.ndarray, np.ndarray]:
        """Khatib (2), (4) or Ge & Cui (10) force and active repulsions; no a-dependence."""
        r_rob, m = self.config.robot_radius_m, len(obs)
        active = np.zeros(m, bool)
        if self.config.name == "khatib1986":
            force = np.asarray(khatib_attraction(q, target.pos, self._khatib), float)
            if m:
                krep = khatib_repulsion(q, bnd.points, r_rob, self._khatib, bnd.inside)
                force, active = force + krep.total, np.asarray(krep.active, bool)
            return force, active
        force = np.asarray(ge_cui_attraction(q, v, target.pos, target.vel, self._gecui).total)
        if m:
            grep = ge_cui_repulsion(q, v, bnd.points, obs.vel, r_rob, self._gecui, bnd.inside)
            force, active = force + grep.total, np.asarray(grep.active, bool)
        return force, active

    def _solve(self, q: np.ndarray, v: np.ndarray, target: TargetState, obs: Obstacles,
               bnd: _Boundary) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(a used by the field, force, active repulsions, converged) by the scheme."""
        c = self.config
        force_of = self._forces(q, v, target, obs, bnd)
        if c.acceleration_scheme == "explicit" or c.name != "yin2009":
            a = self._acc.copy()  # (5) a = F_last / m
            force, active, _ = force_of(a)
            return a, force, active, True
        if len(obs) == 0:
            f_prev, active, case1 = np.zeros(self.ndim), np.zeros(0, bool), np.zeros(0, bool)
        else:
            f_prev, active, case1 = force_of(self._acc)
        if not np.any(active):
            # no active repulsion: F depends on a only through F_att_a (18); closed form
            f_rest = force_of(target.acc)[0]
            a = _attraction_only_acc(f_rest, target.acc, c.mass, c.alpha_a, c.k)
            return a, c.mass * a, active, True
        jac = self._jacobian(q, bnd, case1) if c.k == 2.0 else None
        a, force, converged = _newton_acc(force_of, self._acc, f_prev, jac, c)
        return a, force, active, converged

    def _jacobian(self, q: np.ndarray, bnd: _Boundary, case1: np.ndarray) -> np.ndarray:
        """d/da of ``a - F(a)/m`` for k = 2 with the cases of (19) held: F_att_a (18)
        gives ``2 alpha_a / m``, each case-1 obstacle's F_rep_q3 (31) ``-eta_3 / (m rho)``
        times the projector across the line to it (27)."""
        c, n = self.config, self.ndim
        jac = (1.0 + 2.0 * c.alpha_a / c.mass) * np.eye(n)
        for idx in np.flatnonzero(case1):
            w = bnd.points[idx] - q
            rho = float(np.linalg.norm(w))
            if rho == 0.0:
                continue
            e = w / rho
            jac -= c.eta_3 / (c.mass * max(rho, self._rep.min_distance_m)) * (
                np.eye(n) - np.outer(e, e))
        return jac


def _validated_obstacles(obs: Obstacles, n: int) -> Obstacles:
    radius = np.array(obs.radius_m, dtype=float).reshape(-1)
    m = radius.shape[0]
    arrays = []
    for name in ("pos", "vel", "acc"):
        arr = np.array(getattr(obs, name), dtype=float)
        if arr.size == 0 and m == 0:
            arr = arr.reshape(0, n)
        if arr.shape != (m, n):
            raise PlannerError(f"obstacles.{name} must have shape ({m}, {n}), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise PlannerError(f"obstacles.{name} must be finite")
        arrays.append(arr)
    if not np.all(np.isfinite(radius)) or np.any(radius < 0.0):
        raise PlannerError(f"obstacles.radius_m must be finite and >= 0, got {radius.tolist()}")
    polygons = obs.polygons
    if polygons is not None:
        if len(polygons) != m:
            raise PlannerError(f"obstacles.polygons must have {m} entries, got {len(polygons)}")
        checked: list[np.ndarray | None] = []
        for idx, verts in enumerate(polygons):
            if verts is None:
                checked.append(None)
                continue
            arr = np.array(verts, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3 or not np.all(
                    np.isfinite(arr)):
                raise PlannerError(f"obstacles.polygons[{idx}] must be a finite (v >= 3, 2) "
                                   f"array, got shape {arr.shape}")
            checked.append(arr)
        polygons = tuple(checked)
    return Obstacles(arrays[0], arrays[1], arrays[2], radius, polygons, tuple(obs.ids))


def _bounding_radius(obs: Obstacles) -> np.ndarray:
    radius = np.array(obs.radius_m, dtype=float)
    if obs.polygons is not None:
        for idx, verts in enumerate(obs.polygons):
            if verts is not None:
                radius[idx] = float(np.max(np.linalg.norm(verts, axis=1)))
    return radius


def _attraction_only_acc(f_rest: np.ndarray, a_g: np.ndarray, mass: float, alpha_a: float,
                         k: float) -> np.ndarray:
    """Solve ``m a = F_rest + F_att_a(a)`` (eq. 18) exactly, no repulsion active.

    With ``d = a_g - a = s u`` (s >= 0, |u| = 1), eq. (18) gives
    ``m a_g - F_rest = (m s + alpha_a k s^(k-1)) u``, so ``u`` is along ``b = m a_g - F_rest``
    and s minimises ``phi(s) = m s^2/2 - |b| s + alpha_a s^k`` over s >= 0 (phi' = 0 is the
    force balance; s = 0, a = a_g, is the subgradient solution when k <= 1).
    For k = 2: ``a = (F_rest + 2 alpha_a a_g) / (m + 2 alpha_a)``.
    """
    b = mass * a_g - f_rest
    b_norm = float(np.linalg.norm(b))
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


def _newton_acc(force_of: ForceOf, a_prev: np.ndarray, f_prev: np.ndarray,
                jac0: np.ndarray | None, c: PlannerConfig
                ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Solve ``r(a) = a - F(a)/m = 0`` by Newton's method with a finite-difference Jacobian.

    Starts from the previous tick's acceleration (warm start, ``f_prev`` = F there). The
    field is piecewise affine in ``a`` for k = 2 (eqs. 18, 31, 33), so the Jacobian
    (``jac0``, analytic, or by finite differences when None) is kept between iterations
    (chord method) and refreshed by finite differences only when a step fails; a step
    is halved (up to 8 times) until it does. Stops on convergence, when a fresh Jacobian's
    step fails, or after 3 iterations that did not halve |r| (a kink: the repulsion's
    case switch where ``a_ro`` crosses 0, eq. 30, is a jump in F and no root may exist).

    Returns
    -------
    (a, force, converged)
        The iterate with the smallest |r|, the force there (``m (a - r)``, so no extra
        evaluation) and whether |r| <= tol * max(1, |a|). Which repulsions are active
        does not depend on ``a`` (eq. 19: distance and v_ro only).
    """

    def resid(a: np.ndarray) -> np.ndarray:
        return a - force_of(a)[0] / c.mass

    def done(a: np.ndarray, norm: float) -> bool:
        return norm <= c.implicit_tol_m_s2 * max(1.0, float(np.linalg.norm(a)))

    a = a_prev.copy()
    r = a - f_prev / c.mass
    best_a, best_r, best_norm = a, r, float(np.linalg.norm(r))
    jac, stalls = (jac0 if jac0 is not None else _fd_jacobian(resid, a, r)), 0
    for _ in range(c.implicit_max_iter):
        if done(best_a, best_norm) or stalls >= 3:
            break
        step = _backtrack(resid, a, r, jac)
        if step is None:
            jac = _fd_jacobian(resid, a, r)
            step = _backtrack(resid, a, r, jac)
            if step is None:
                break
        a, r = step
        norm = float(np.linalg.norm(r))
        stalls = stalls + 1 if norm > 0.5 * best_norm else 0
        if norm < best_norm:
            best_a, best_r, best_norm = a, r, norm
    return best_a, c.mass * (best_a - best_r), done(best_a, best_norm)


def _fd_jacobian(resid: Callable[[np.ndarray], np.ndarray], a: np.ndarray,
                 r: np.ndarray) -> np.ndarray:
    n = a.shape[0]
    h = 1e-7 * max(1.0, float(np.linalg.norm(a)))
    jac = np.empty((n, n))
    for col in range(n):
        e = np.zeros(n)
        e[col] = h
        jac[:, col] = (resid(a + e) - r) / h
    return jac


def _backtrack(resid: Callable[[np.ndarray], np.ndarray], a: np.ndarray, r: np.ndarray,
               jac: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A Newton step ``-J^-1 r``, halved until |r| falls; None if it never does."""
    try:
        delta = -np.linalg.solve(jac, r)
    except np.linalg.LinAlgError:
        return None
    norm = float(np.linalg.norm(r))
    for _ in range(8):
        cand = a + delta
        r_cand = resid(cand)
        if np.all(np.isfinite(r_cand)) and float(np.linalg.norm(r_cand)) < norm:
            return cand, r_cand
        delta = 0.5 * delta
    return None
