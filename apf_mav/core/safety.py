"""Safety filter: a robust braking control barrier function on every planner's command.

The planner proposes an acceleration ``u0``; the filter returns the nearest ``u`` (in the
least-squares sense) that keeps every obstacle's and boundary's barrier, plus the
acceleration and speed limits. Full derivation, assumptions and the guarantee in plain
words: ``docs/safety.md``. Sources: Wang, Ames & Egerstedt 2017 (doi
10.1109/TRO.2017.2659725, the braking barrier ``h = sqrt(2 a (d - D_s)) + n.dv``); Ames et
al. 2019 (arXiv 1903.11199, the CBF-QP); Agrawal & Sreenath 2017 (RSS, the discrete-time
condition ``h_{k+1} >= (1 - lambda) h_k``).

Per row (obstacle j or boundary half-space), with ``d`` its surface gap (m), ``n`` its
outward unit normal (gradient of the signed distance), ``rate = n.(v - v_o)`` (m/s),
``A`` the obstacle's acceleration bound, ``a_max`` the robot's, ``T`` the tick,
``tau`` the latency, ``D = margin_m + k_sigma sigma`` and
``a' = (1 - control_margin) a_max - A``::

    phi(s)  = sign(s) sqrt(2 a' |s|)                    (odd extension below D)
    H       = phi(d + rate tau - c1 - D) + rate - c2    c1 = (a_max + A) tau^2 / 2,
                                                        c2 = (a_max + A) tau
    (the barrier at the moment the command takes effect, whatever the robot does
    within a_max during the latency: "the latency in D_s")

One tick of a zero-order-held ``u`` (``mu = n.u``), any obstacle with ``|a_o| <= A``:
the signed distance of a convex set is convex, so ``d' >= d + n.(r' - r)`` and
(looking back from the next state with the 1/dist Hessian bound of the distance)
``rate' >= rate + (mu - A) T - c_k``, ``c_k = (a_max + A)^2 T^3 / (8 (d + R_rob - |delta|))``.
``H`` is increasing in ``d`` and ``rate``, so ``H' >= phi(S0 + B mu) + C0 + T mu`` with

    S0 = d + rate (T + tau) - A T^2 / 2 - A tau T - c_k tau - c1 - D,   B = T^2/2 + T tau
    C0 = rate - A T - c_k - c2

and ``H' >= target`` is the single linear row ``n.u >= mu*``, exactly: with
``beta = T / B``, ``K = target - C0 + beta S0``, ``z = 2|K| / (sqrt(2a') + sqrt(2a' +
4 beta |K|))``, ``mu* = (sign(K) z^2 - S0) / B``. The row also keeps the gap's lower
bound ``d + rate t + (mu - A) t^2 / 2 >= D`` between the ticks (``no_dip``). Targets:
``(1 - lambda) H`` (decay, ``lambda = min(1, gain_1_s dt)``) and ``min(0, (1 - lambda) H)``
(invariance), which full acceleration ``u = a_max n`` meets for one obstacle with H >= 0
when ``control_margin a_max T >= c_k`` and the speed limit lets it (docs/safety.md, 3.5).

Each tick: the nominal ``u0`` if it keeps every row and the limits (no QP); else
``min |u - u0|^2`` over the rows and the balls ``|u| <= a_max``, ``|v + u T| <= v_max``
(:mod:`apf_mav.core.safety_qp`: an exact closed form when one row and the acceleration
ball decide, else DAQP with tangent cuts of the balls), by stages, strictest first:

1. ``worst_case``: each obstacle's row is the stricter of its true-velocity row and the row
   for the same obstacle turned straight at the robot at its current speed
   (``rate = n.v - |v_o|``: robust to instant reversals), decay, then invariance; a
   cooperative obstacle (a fleet vehicle running this filter) has no worst case: its row
   is half the pair's reciprocal row (``A = 0``, the pair's limits twice the robot's);
2. ``true_velocity``: the true-velocity rows alone, decay, then invariance;
3. ``fallback`` (reported ``infeasible``, counted): the invariance rows, nearest first:
   the longest run of the nearest rows that can be kept together kept exactly, the
   farther ones with slack (weight ``slack_weight``), nearest full acceleration
   ``a_max n`` away from the most threatening row (lowest ``H``).

Rows no admissible ``u`` can violate (``mu* <= -a_max``) never enter a QP, so a thousand
far obstacles cost vector arithmetic only. Output: always finite, ``|u| <= a_max``,
``|v + u T| <= max(v_max, |v| - a_max T / 2)`` (the speed limit, or the fastest allowed
slowing when the robot is already beyond it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apf_mav.core.geometry import Boundary, obstacle_boundary
from apf_mav.core.safety_build import RowBuilder
from apf_mav.core.safety_config import SafetyConfig, SafetyConfigError
from apf_mav.core.safety_qp import LimitBalls, max_margin, nearest_first, solve_rows
from apf_mav.core.safety_rows import STAGE_NAMES, BarrierRows

__all__ = ["BarrierRows", "Boundary", "SafetyConfig", "SafetyConfigError", "SafetyFilter",
           "SafetyReport", "obstacle_boundary"]

Array = np.ndarray
_ROW_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class SafetyReport:
    """One tick of the filter.

    Attributes
    ----------
    acc_m_s2 : array (n,)
        The filtered acceleration command (finite, within the limits).
    active_rows : tuple of int
        Obstacles (input order) whose barrier row binds at the output.
    infeasible : bool
        No command kept every true-velocity row within the limits this tick.
    fallback : bool
        The fallback command was used (exactly when ``infeasible``).
    min_barrier : float
        Smallest barrier ``H`` over obstacles and boundaries this tick (m/s; ``inf``
        without any; negative: the state is already outside the safe set).
    boundaries_active : tuple of str
        Boundary rows binding at the output: ``"geofence[i]"`` (edge i from vertex i),
        ``"altitude_floor"``, ``"altitude_ceiling"``.
    stage : str
        ``"nominal"`` (u0 kept), ``"squeeze"`` (u0 turned toward the way out of several
        closing rows, then kept), ``"worst_case"``, ``"true_velocity"``, ``"fallback"``,
        ``"off"``.
    modified : bool
        The command differs from the nominal one.
    rows : int
        Barrier rows that entered the QP (after dropping the ones that cannot bind).
    infeasible_ticks, ticks : int
        Running counts since the filter was made or reset.
    """

    acc_m_s2: Array
    active_rows: tuple[int, ...]
    infeasible: bool
    fallback: bool
    min_barrier: float
    boundaries_active: tuple[str, ...]
    stage: str
    modified: bool
    rows: int
    infeasible_ticks: int
    ticks: int


def _vec(name: str, value: object, shape: tuple[int, ...]) -> Array:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0 and shape[0] == 0:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _within_limits(u: Array, v: Array, dt: float, a_max: float, v_max: float) -> bool:
    """``|u| <= a_max`` and ``|v + u dt| <= v_max`` (the nominal fast path's test)."""
    w = v + u * dt
    return bool(float(u @ u) <= a_max * a_max and float(w @ w) <= v_max * v_max)


class SafetyFilter:
    """The per-tick filter; holds the boundary rows and the infeasible-tick counters.

    Parameters
    ----------
    config : SafetyConfig
    ndim : int
        2 (x, y) or 3 (x, y, z) local NED.
    max_speed_m_s, max_accel_m_s2 : float
        The robot's limits (``|v_cmd|``, ``|u|``).
    robot_radius_m : float
        The robot's radius (the geofence and altitude gaps are to its surface).

    Raises
    ------
    ValueError
        When ``obstacle_accel_bound_m_s2 >= (1 - control_margin) max_accel_m_s2`` (no
        braking margin left), altitudes are set in 2-D, or a limit is not positive.
    """

    def __init__(self, config: SafetyConfig, ndim: int, max_speed_m_s: float,
                 max_accel_m_s2: float, robot_radius_m: float = 0.0) -> None:
        if ndim not in (2, 3):
            raise ValueError(f"ndim must be 2 or 3, got {ndim}")
        self.config, self.ndim = config, ndim
        self.max_speed_m_s = _positive("max_speed_m_s", max_speed_m_s)
        self.max_accel_m_s2 = _positive("max_accel_m_s2", max_accel_m_s2)
        r = float(robot_radius_m)
        if not (math.isfinite(r) and r >= 0.0):
            raise ValueError(f"robot_radius_m must be finite and >= 0, got {robot_radius_m!r}")
        self.robot_radius_m = r
        brake = (1.0 - config.control_margin) * self.max_accel_m_s2
        if config.mode == "cbf" and not config.obstacle_accel_bound_m_s2 < brake:
            raise SafetyConfigError(
                "planner.safety.obstacle_accel_bound_m_s2",
                f"planner.safety.obstacle_accel_bound_m_s2 = "
                f"{config.obstacle_accel_bound_m_s2} must be below (1 - "
                f"planner.safety.control_margin) * max_accel_m_s2 = {brake:g}: the robot "
                "must out-brake every obstacle")
        if ndim == 2 and (config.altitude_floor_m is not None
                          or config.altitude_ceiling_m is not None):
            raise SafetyConfigError("planner.safety.altitude_floor_m",
                                    "planner.safety.altitude_floor_m / altitude_ceiling_m "
                                    "need ndim = 3 (a 2-D plan has no altitude)")
        self._brake = brake
        self._build = RowBuilder(config, ndim, self.max_accel_m_s2, brake, r)
        self.ticks = 0
        self.infeasible_ticks = 0

    def reset(self) -> None:
        """Zero the counters."""
        self.ticks = self.infeasible_ticks = 0

    # -- the tick ---------------------------------------------------------------------

    def filter(self, pos_m: Array, vel_m_s: Array, acc_nominal_m_s2: Array, dt_s: float,
               distance_m: Array, normal: Array, obs_vel_m_s: Array,
               obs_acc_m_s2: Array | None = None,
               pos_sigma_m: Array | None = None,
               cooperative: Array | None = None) -> SafetyReport:
        """Filter one tick's nominal acceleration.

        Parameters
        ----------
        pos_m, vel_m_s, acc_nominal_m_s2 : array (n,)
            Robot position (m), velocity (m/s) and the planner's acceleration (m/s^2).
        dt_s : float
            The tick ``T`` (s): the command is held for it.
        distance_m : array (m,)
            Each obstacle's signed surface gap to the robot (m; see
            :func:`~apf_mav.core.geometry.obstacle_boundary`).
        normal : array (m, n)
            Outward unit normals (from the obstacle toward the robot).
        obs_vel_m_s, obs_acc_m_s2 : array (m, n)
            Obstacle velocities and accelerations (estimates); an estimated
            ``|a| > A_o`` tightens that obstacle's bound (up to halfway to ``a'`` = 0).
        pos_sigma_m : array (m,), optional
            Position standard deviation of each estimate (m), times ``k_sigma`` in D.
        cooperative : array (m,) of bool, optional
            Obstacles that are vehicles running this filter with the same limits (the
            fleet): their rows are the pair's reciprocal rows, half each, with no worst
            case (docs/safety.md, 3.8).

        Raises
        ------
        ValueError
            On a misshapen or non-finite input.
        """
        p, v, u0, dt, d, nrm, vo, ao, sig = self._checked(
            pos_m, vel_m_s, acc_nominal_m_s2, dt_s, distance_m, normal, obs_vel_m_s,
            obs_acc_m_s2, pos_sigma_m)
        self.ticks += 1
        if self.config.mode == "off":
            return self._report(u0, u0, (), (), False, math.inf, "off", 0)
        coop = None
        if cooperative is not None:
            coop = np.asarray(cooperative, dtype=bool).reshape(-1)
            if coop.shape != d.shape:
                raise ValueError(f"cooperative must have shape {d.shape}, got {coop.shape}")
        return self._filter(v, u0, dt, self._build.rows(p, v, dt, d, nrm, vo, ao, sig,
                                                        screen=True, coop=coop))

    def filter_trusted(self, pos_m: Array, vel_m_s: Array, acc_nominal_m_s2: Array,
                       dt_s: float, distance_m: Array, normal: Array, obs_vel_m_s: Array,
                       obs_acc_m_s2: Array | None = None,
                       pos_sigma_m: Array | None = None,
                       cooperative: Array | None = None) -> SafetyReport:
        """:meth:`filter` without the input check, for inputs validated where they entered
        (float64, finite, the shapes of :meth:`filter`, ``dt_s > 0``, sigmas >= 0,
        ``cooperative`` bool (m,)): the planner's
        :meth:`~apf_mav.core.planner.Planner.step_trusted`."""
        self.ticks += 1
        if self.config.mode == "off":
            return self._report(acc_nominal_m_s2, acc_nominal_m_s2, (), (), False, math.inf,
                                "off", 0)
        rows = self._build.rows(pos_m, vel_m_s, dt_s, distance_m, normal, obs_vel_m_s,
                                obs_acc_m_s2, pos_sigma_m, screen=True, coop=cooperative)
        return self._filter(vel_m_s, acc_nominal_m_s2, dt_s, rows)

    def _checked(self, pos_m: Array, vel_m_s: Array, acc_m_s2: Array, dt_s: float,
                 distance_m: Array, normal: Array, obs_vel_m_s: Array,
                 obs_acc_m_s2: Array | None, pos_sigma_m: Array | None
                 ) -> tuple[Array, Array, Array, float, Array, Array, Array, Array | None,
                            Array | None]:
        n = self.ndim
        d = np.asarray(distance_m, dtype=np.float64).reshape(-1)
        m = d.shape[0]
        arrays = [("pos_m", pos_m, (n,)), ("vel_m_s", vel_m_s, (n,)),
                  ("acc_nominal_m_s2", acc_m_s2, (n,)), ("normal", normal, (m, n)),
                  ("obs_vel_m_s", obs_vel_m_s, (m, n))]
        if obs_acc_m_s2 is not None:
            arrays.append(("obs_acc_m_s2", obs_acc_m_s2, (m, n)))
        if pos_sigma_m is not None:
            arrays.append(("pos_sigma_m", pos_sigma_m, (m,)))
        out = [np.asarray(x, dtype=np.float64) for _, x, _ in arrays]
        total = float(d.sum()) + sum(float(x.sum()) for x in out)
        if not math.isfinite(total) or any(x.shape != s for x, (_, _, s) in
                                           zip(out, arrays, strict=True)):
            out = [_vec(name, x, s) for name, x, s in arrays]   # names the culprit
            _vec("distance_m", d, (m,))
        dt = _positive("dt_s", dt_s)
        ao = out[5] if obs_acc_m_s2 is not None else None
        sig = out[-1] if pos_sigma_m is not None else None
        if sig is not None and np.any(sig < 0.0):
            raise ValueError("pos_sigma_m must be >= 0")
        return out[0], out[1], out[2], dt, d, out[3], out[4], ao, sig

    def barrier_rows(self, pos_m: Array, vel_m_s: Array, dt_s: float, distance_m: Array,
                     normal: Array, obs_vel_m_s: Array, obs_acc_m_s2: Array | None = None,
                     pos_sigma_m: Array | None = None,
                     cooperative: Array | None = None) -> BarrierRows:
        """The rows ``n . u >= mu`` the filter would use this tick (same inputs as
        :meth:`filter`): for inspection, logging and tests of the constraint set."""
        p, v, _, dt, d, nrm, vo, ao, sig = self._checked(pos_m, vel_m_s, np.zeros(self.ndim),
                                                         dt_s, distance_m, normal,
                                                         obs_vel_m_s, obs_acc_m_s2,
                                                         pos_sigma_m)
        coop = None if cooperative is None else np.asarray(cooperative, dtype=bool)
        return self._build.rows(p, v, dt, d, nrm, vo, ao, sig, coop=coop)

    def _squeezed(self, v: Array, u0: Array, dt: float, rows: BarrierRows) -> Array:
        """The nominal command, turned toward the way out when several rows close in.

        Each row alone can always be kept (docs/safety.md, 3.5), but two or more can
        squeeze the robot (a pincer, a crowd closing in): the first stage's rows then have
        a small common margin ``m = max_u min_j (n_j . u - mu_j)`` before they have none.
        While ``m`` is below ``squeeze * a_max`` (with two or more rows near binding,
        ``mu_j > -a_max / 2``) the nominal moves toward the command with the largest
        margin, by the fraction ``(squeeze a_max - m) / (squeeze a_max)``: the robot
        leaves the squeeze while it still can. It changes only the nominal, so the rows
        still hold.
        """
        a_max, frac = self.max_accel_m_s2, self.config.squeeze
        first = rows.first()
        near = np.flatnonzero(first > -0.5 * a_max)
        if frac <= 0.0 or near.shape[0] < 2:
            return u0
        u_esc, margin = max_margin(rows.normals[near], first[near],
                                   LimitBalls.make(v, dt, a_max, self.max_speed_m_s), u0)
        thr = frac * a_max
        if margin >= thr:
            return u0
        return np.asarray(u0 + min(1.0, (thr - margin) / thr) * (u_esc - u0))

    def _filter(self, v: Array, u_nominal: Array, dt: float,
                rows: BarrierRows) -> SafetyReport:
        a_max, normals = self.max_accel_m_s2, rows.normals
        h = rows.h
        min_barrier = float(h.min()) if h.shape[0] else math.inf
        first = rows.first()
        u0 = self._squeezed(v, u_nominal, dt, rows)
        # rows with mu <= -a_max hold for every |u| <= a_max: they never enter a QP
        if _within_limits(u0, v, dt, a_max, self.max_speed_m_s) and bool(
                (normals @ u0 >= first - _ROW_TOL).all()):
            return self._report(u0, u_nominal, (), (), False, min_barrier,
                                "nominal" if u0 is u_nominal else "squeeze",
                                int(np.count_nonzero(first > -a_max)))
        balls = LimitBalls.make(v, dt, a_max, self.max_speed_m_s)

        def attempt(i: int) -> tuple[Array | None, Array]:
            mu = rows.stage(i)
            idx = np.flatnonzero(mu > -a_max)
            return solve_rows(u0, normals[idx], mu[idx], balls, None), idx

        # The stages only relax from first to last, so after the first, try the last: when
        # it fails they all do (fallback); else the strictest between that succeeds.
        found: dict[int, tuple[Array, Array]] = {}
        for i in (0, 3, 1, 2):
            u, idx = attempt(i)
            if u is not None:
                found[i] = (u, idx)
            if (u is not None and i != 3) or (u is None and i == 3):
                break
        if found:
            best = min(found)
            u, idx = found[best]
            return self._done(u, u_nominal, rows, rows.stage(best), idx, min_barrier,
                              STAGE_NAMES[best])
        mu = rows.invariant_true()
        idx = np.flatnonzero(mu > -a_max)
        u_brake = balls.into(a_max * normals[int(np.argmin(rows.h))])
        order = rows.h if rows.gap is None else rows.gap
        u = nearest_first(u_brake, normals[idx], mu[idx], order[idx], balls,
                          self.config.slack_weight)
        self.infeasible_ticks += 1
        return self._done(u if u is not None else u_brake, u_nominal, rows, mu, idx,
                          min_barrier, "fallback")

    def _done(self, u: Array, u0: Array, rows: BarrierRows, mu: Array, idx: Array,
              min_barrier: float, stage: str) -> SafetyReport:
        tol = 1e-6 * max(1.0, self.max_accel_m_s2)
        binding = idx[rows.normals[idx] @ u - mu[idx] <= tol].tolist()
        m = rows.obstacles
        obstacles = tuple(rows.obstacle_index(i) for i in binding if i < m)
        bounds = tuple(rows.names[i - m] for i in binding if i >= m)
        return self._report(u, u0, obstacles, bounds, stage == "fallback", min_barrier, stage,
                            len(idx))

    def _report(self, u: Array, u0: Array, active: tuple[int, ...], bounds: tuple[str, ...],
                infeasible: bool, min_barrier: float, stage: str, rows: int) -> SafetyReport:
        return SafetyReport(acc_m_s2=np.array(u, dtype=np.float64), active_rows=active,
                            infeasible=infeasible, fallback=infeasible,
                            min_barrier=min_barrier, boundaries_active=bounds, stage=stage,
                            modified=bool((u != u0).any()), rows=rows,
                            infeasible_ticks=self.infeasible_ticks, ticks=self.ticks)
