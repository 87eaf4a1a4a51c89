"""The safety filter: config, the closed-form rows, the QP, the fallback, boundaries."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from apf_mav.core.geometry import obstacle_boundary
from apf_mav.core.safety import SafetyConfig, SafetyFilter
from apf_mav.core.safety_qp import LimitBalls, one_row, solve_rows
from apf_mav.core.safety_rows import braking_barrier, no_dip, signed_root, thresholds

pytestmark = pytest.mark.unit

A_MAX, V_MAX, R_ROB = 3.0, 4.0, 0.5


# -- config -------------------------------------------------------------------------------

def test_config_defaults_and_mapping_round_trip() -> None:
    cfg = SafetyConfig()
    assert cfg.mode == "cbf" and cfg.geofence == () and cfg.altitude_floor_m is None
    data = {"mode": "cbf", "obstacle_accel_bound_m_s2": 1, "latency_s": 0.2,
            "geofence": [[0, 0], [10, 0], [10, 10], [0, 10]], "altitude_floor_m": 2,
            "altitude_ceiling_m": 50.0}
    cfg = SafetyConfig.from_mapping(data)
    assert cfg.obstacle_accel_bound_m_s2 == 1.0 and isinstance(cfg.altitude_floor_m, float)
    assert cfg.geofence == ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
    assert SafetyConfig.from_mapping(cfg.to_mapping()) == cfg


@pytest.mark.parametrize(("data", "message"), [
    ({"gamma": 1.0}, r"unknown key planner.safety.gamma; known keys in \[planner.safety\]: mode"),
    ({"mode": "qp"}, "planner.safety.mode must be one of cbf, off"),
    ({"gain_1_s": 0.0}, r"planner.safety.gain_1_s = 0.0 is out of range: allowed 0.001 <= value"),
    ({"control_margin": 0.95}, "safety.control_margin .* allowed 0 <= value <= 0.9"),
    ({"latency_s": -0.1}, "safety.latency_s"),
    ({"margin_m": math.inf}, "safety.margin_m must be finite"),
    ({"k_sigma": "2"}, "safety.k_sigma must be a number"),
    ({"geofence": [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]},
     "planner.safety.geofence: polygon is not convex"),
    ({"geofence": [[0, 0], [1, 1]]}, "planner.safety.geofence: polygon vertices must have shape"),
    ({"altitude_floor_m": 10, "altitude_ceiling_m": 5}, "altitude_floor_m .* must be below"),
    ({"altitude_floor_m": True}, "altitude_floor_m must be a number"),
])
def test_config_refuses_bad_values_naming_the_key(data: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SafetyConfig.from_mapping(data)


def test_filter_refuses_an_obstacle_bound_it_cannot_out_brake_and_altitudes_in_2d() -> None:
    with pytest.raises(ValueError, match=r"obstacle_accel_bound_m_s2 = 2.7 must be below .* 2.7"):
        SafetyFilter(SafetyConfig(obstacle_accel_bound_m_s2=2.7), 2, V_MAX, A_MAX)
    with pytest.raises(ValueError, match="need ndim = 3"):
        SafetyFilter(SafetyConfig(altitude_floor_m=1.0), 2, V_MAX, A_MAX)
    with pytest.raises(ValueError, match="max_accel_m_s2 must be a finite number > 0"):
        SafetyFilter(SafetyConfig(), 2, V_MAX, 0.0)
    SafetyFilter(SafetyConfig(mode="off", obstacle_accel_bound_m_s2=50.0), 2, V_MAX, A_MAX)


def test_filter_names_a_bad_input() -> None:
    f = SafetyFilter(SafetyConfig(), 2, V_MAX, A_MAX, R_ROB)
    ok = {"distance_m": [1.0], "normal": [[1.0, 0.0]], "obs_vel_m_s": [[0.0, 0.0]]}
    with pytest.raises(ValueError, match=r"normal must have shape \(1, 2\)"):
        f.filter(np.zeros(2), np.zeros(2), np.zeros(2), 0.1, **{**ok, "normal": [1.0, 0.0]})
    with pytest.raises(ValueError, match="obs_vel_m_s must be finite"):
        f.filter(np.zeros(2), np.zeros(2), np.zeros(2), 0.1,
                 **{**ok, "obs_vel_m_s": [[math.nan, 0.0]]})
    with pytest.raises(ValueError, match="dt_s must be a finite number > 0"):
        f.filter(np.zeros(2), np.zeros(2), np.zeros(2), 0.0, **ok)
    with pytest.raises(ValueError, match="pos_sigma_m must be >= 0"):
        f.filter(np.zeros(2), np.zeros(2), np.zeros(2), 0.1, **ok, pos_sigma_m=[-1.0])


# -- the barrier and its rows ---------------------------------------------------------------

def test_barrier_hand_derived() -> None:
    # no latency: H = sqrt(2 a' (d - D)) + rate; a' = 2.7 - 1 = 1.7, d - D = 2.5 - 0.5 = 2
    h = braking_barrier(np.array([2.5, 0.3]), np.array([-1.0, 0.0]), 0.5, 1.0, 2.7, 3.0, 0.0)
    np.testing.assert_allclose(h, [math.sqrt(6.8) - 1.0, -math.sqrt(2 * 1.7 * 0.2)])
    # latency 0.1: the gap when the command acts, d + rate tau - (a_max + A) tau^2 / 2, and
    # the closing speed grown by (a_max + A) tau
    h = braking_barrier(np.array([2.5]), np.array([-1.0]), 0.5, 1.0, 2.7, 3.0, 0.1)
    s = 2.5 - 0.1 - 0.5 * 4.0 * 0.01 - 0.5
    assert h[0] == pytest.approx(math.sqrt(2 * 1.7 * s) - 1.0 - 0.4)
    np.testing.assert_allclose(signed_root(np.array([-2.0, 0.0, 2.0]), np.array(1.0)),
                               [-2.0, 0.0, 2.0])


def lower_bound_next(th, mu: np.ndarray, a_prime: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """H' >= phi(S0 + B mu) + C0 + T mu, from the stored constants (T = beta B)."""
    return signed_root(th.s0 + th.b * mu, np.asarray(a_prime)) + th.c0 + th.beta * th.b * mu


def test_row_threshold_is_the_exact_root_of_the_one_tick_bound() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        k = 5
        gap, rate = rng.uniform(-0.5, 6.0, k), rng.uniform(-5.0, 5.0, k)
        dt, tau = float(rng.choice([0.02, 0.1, 0.3])), float(rng.choice([0.0, 0.15]))
        th = thresholds(gap, rate, 0.3, 1.0, rng.uniform(0.0, 0.01, k), 2.7, 3.0, tau, dt, 0.2)
        th = dataclasses.replace(th, dip=np.full(k, -np.inf))  # the root alone (dip: below)
        a_p = 1.7
        for target in (th.target, np.minimum(th.target, 0.0)):
            mu = th.mu(target)
            np.testing.assert_allclose(lower_bound_next(th, mu, a_p), target, atol=1e-9)
            # increasing in mu: a little more satisfies it strictly, a little less does not
            assert np.all(lower_bound_next(th, mu + 1e-6, a_p) > target)
            assert np.all(lower_bound_next(th, mu - 1e-6, a_p) < target)


def test_no_dip_is_the_least_braking_that_keeps_the_gap_within_the_tick() -> None:
    def lowest(s: float, rate: float, c: float, dt: float) -> float:
        """min over [0, T] of s + rate t + c t^2 / 2: the ends, and the vertex if inside."""
        cands = [s, s + rate * dt + 0.5 * c * dt * dt]
        if c > 0.0 and 0.0 < -rate / c < dt:
            cands.append(s - rate * rate / (2.0 * c))
        return min(cands)

    rng = np.random.default_rng(4)
    for _ in range(2000):
        s, rate = float(rng.uniform(-0.2, 1.0)), float(rng.uniform(-4.0, 2.0))
        dt, a_o = float(rng.choice([0.05, 0.3])), 1.0
        mu = float(no_dip(np.array([s]), np.array([rate]), a_o, dt)[0])
        if s <= 0.0:
            assert mu == -np.inf               # already inside D: the barrier decides
            continue
        eps = 1e-6 * max(1.0, abs(mu))
        assert lowest(s, rate, mu + eps - a_o, dt) >= -1e-12
        assert lowest(s, rate, mu - eps - a_o, dt) < 0.0


def test_head_on_the_one_tick_bound_is_exact() -> None:
    """A robot and an obstacle on one line, the obstacle accelerating at the robot at A:
    no rotation of the normal, so H' equals the bound at mu = n.u (up to c_k)."""
    cfg = SafetyConfig(latency_s=0.0, margin_m=0.2)
    f = SafetyFilter(cfg, 2, V_MAX, A_MAX, R_ROB)
    dt, a_o = 0.1, cfg.obstacle_accel_bound_m_s2
    q, v = np.zeros(2), np.array([1.5, 0.0])
    pos, vel = np.array([4.0, 0.0]), np.array([-0.5, 0.0])
    b = obstacle_boundary(q, pos[None], np.array([1.0]), None, R_ROB)
    rows = f.barrier_rows(q, v, dt, b.clearance_m, b.normals, vel[None])
    for mu in (-3.0, -1.0, 0.0, 2.0):
        u = mu * b.normals[0]
        q1, v1 = q + v * dt + 0.5 * u * dt * dt, v + u * dt
        acc = a_o * b.normals[0]                 # straight at the robot
        pos1, vel1 = pos + vel * dt + 0.5 * acc * dt * dt, vel + acc * dt
        b1 = obstacle_boundary(q1, pos1[None], np.array([1.0]), None, R_ROB)
        h1 = braking_barrier(b1.clearance_m, b1.normals @ (v1 - vel1), cfg.margin_m, a_o,
                             2.7, A_MAX, 0.0)
        bound = lower_bound_next(rows.both, np.array([mu]), 1.7)[0]
        assert h1[0] == pytest.approx(bound, abs=1e-3) and h1[0] >= bound - 1e-12


# -- the QP --------------------------------------------------------------------------------

def grid_optimum(u0: np.ndarray, normals: np.ndarray, mu: np.ndarray, balls: LimitBalls,
                 step: float) -> tuple[float, float]:
    """(min |u - u0|^2 over feasible grid points (inf if none), best min-row margin)."""
    g = np.arange(-balls.a_max, balls.a_max + step / 2, step)
    u = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    inside = (np.einsum("ij,ij->i", u, u) <= balls.a_max ** 2) & (
        np.linalg.norm(u - balls.centre, axis=1) <= balls.radius)
    u = u[inside]
    margin = (u @ normals.T - mu).min(axis=1) if len(mu) else np.full(len(u), np.inf)
    feasible = margin >= 0.0
    cost = np.einsum("ij,ij->i", u - u0, u - u0)
    best = float(cost[feasible].min()) if np.any(feasible) else math.inf
    return best, float(margin.max())


def test_qp_matches_a_brute_force_grid() -> None:
    rng = np.random.default_rng(1)
    step = 0.01  # 1,000 x 1,000 candidates a case: the bounds below scale with it
    checked = 0
    for _ in range(120):
        k = int(rng.integers(1, 4))
        ang = rng.uniform(0.0, 2 * math.pi, k)
        normals = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        mu = rng.uniform(-3.0, 2.5, k)
        v = rng.uniform(-4.0, 4.0, 2)
        balls = LimitBalls.make(v, 0.2, A_MAX, V_MAX)
        u0 = rng.uniform(-5.0, 5.0, 2)
        best, margin = grid_optimum(u0, normals, mu, balls, step)
        u = solve_rows(u0, normals, mu, balls, None)
        if abs(margin) < 2 * step:
            continue                      # feasibility undecidable at this resolution
        checked += 1
        if math.isinf(best):
            assert u is None
            continue
        assert u is not None and balls.contains(u)
        assert np.all(normals @ u >= mu - 1e-8)
        cost = float((u - u0) @ (u - u0))
        assert cost <= best + 1e-9                       # no grid point does better
        assert best - cost <= 4 * step * (1 + math.sqrt(best))  # and the grid comes close
    assert checked > 80


def test_one_row_closed_form_against_brute_force_in_3d() -> None:
    rng = np.random.default_rng(2)
    dirs = rng.normal(size=(400_000, 3))
    r = A_MAX * np.cbrt(rng.uniform(0.0, 1.0, len(dirs)))
    pts = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * r[:, None]
    for _ in range(60):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        mu = float(rng.uniform(-2.9, 2.9))
        u0 = rng.uniform(-6.0, 6.0, 3)
        u = one_row(u0, n, mu, A_MAX)
        assert u @ n >= mu - 1e-12 and np.linalg.norm(u) <= A_MAX + 1e-12
        ok = pts[pts @ n >= mu]
        assert (u - u0) @ (u - u0) <= np.min(np.einsum("ij,ij->i", ok - u0, ok - u0)) + 1e-9


# -- the filter ----------------------------------------------------------------------------

def boxed_in(gap: float, closing: float) -> dict:
    """Two obstacles on either side of the robot (x axis), both closing at ``closing``."""
    pos = np.array([[-(gap + 1.5), 0.0], [gap + 1.5, 0.0]])
    vel = np.array([[closing, 0.0], [-closing, 0.0]])
    b = obstacle_boundary(np.zeros(2), pos, np.array([1.0, 1.0]), None, R_ROB)
    return {"distance_m": b.clearance_m, "normal": b.normals, "obs_vel_m_s": vel}


def test_fallback_exactly_when_no_command_keeps_every_row() -> None:
    """Infeasible iff the grid finds no u keeping the loosest rows (true velocity,
    invariance) within the limits; the fallback is taken exactly then and counted."""
    f = SafetyFilter(SafetyConfig(latency_s=0.0), 2, V_MAX, A_MAX, R_ROB)
    seen = {True: 0, False: 0}
    for gap in np.linspace(0.3, 3.0, 10):
        for closing in np.linspace(0.0, 3.0, 10):
            obs = boxed_in(float(gap), float(closing))
            rows = f.barrier_rows(np.zeros(2), np.zeros(2), 0.1, **obs)
            mu = rows.invariant_true()
            balls = LimitBalls.make(np.zeros(2), 0.1, A_MAX, V_MAX)
            _, margin = grid_optimum(np.zeros(2), rows.normals, mu, balls, 0.01)
            before = f.infeasible_ticks
            rep = f.filter(np.zeros(2), np.zeros(2), np.array([0.0, 1.0]), 0.1, **obs)
            assert rep.fallback == rep.infeasible == (rep.stage == "fallback")
            assert f.infeasible_ticks == before + int(rep.infeasible)
            if abs(margin) > 0.02:
                assert rep.infeasible == (margin < 0.0)
                seen[rep.infeasible] += 1
            if rep.infeasible:  # the fallback: full braking, violating the rows least
                assert np.linalg.norm(rep.acc_m_s2) <= A_MAX + 1e-12
    assert seen[True] > 5 and seen[False] > 5


def test_mode_off_returns_the_nominal_command() -> None:
    f = SafetyFilter(SafetyConfig(mode="off"), 2, V_MAX, A_MAX, R_ROB)
    rep = f.filter(np.zeros(2), np.zeros(2), np.array([50.0, 0.0]), 0.1, **boxed_in(0.1, 3.0))
    np.testing.assert_array_equal(rep.acc_m_s2, [50.0, 0.0])
    assert rep.stage == "off" and not rep.modified and rep.min_barrier == math.inf


def test_far_obstacles_need_no_rows_and_leave_the_command_alone() -> None:
    f = SafetyFilter(SafetyConfig(), 2, V_MAX, A_MAX, R_ROB)
    pos = np.random.default_rng(3).uniform(50.0, 100.0, (1000, 2))
    b = obstacle_boundary(np.zeros(2), pos, np.full(1000, 0.5), None, R_ROB)
    rep = f.filter(np.zeros(2), np.array([1.0, 1.0]), np.array([1.0, 0.5]), 0.05,
                   b.clearance_m, b.normals, np.zeros((1000, 2)))
    assert rep.stage == "nominal" and rep.rows == 0 and not rep.modified
    np.testing.assert_array_equal(rep.acc_m_s2, [1.0, 0.5])


def test_a_binding_row_is_reported_and_brakes_along_its_normal() -> None:
    f = SafetyFilter(SafetyConfig(latency_s=0.0), 2, V_MAX, A_MAX, R_ROB)
    pos = np.array([[30.0, 30.0], [2.5, 0.0]])      # the second one ahead, 1 m gap
    b = obstacle_boundary(np.zeros(2), pos, np.array([0.5, 1.0]), None, R_ROB)
    rep = f.filter(np.zeros(2), np.array([1.5, 0.0]), np.array([1.0, 0.5]), 0.05,
                   b.clearance_m, b.normals, np.zeros((2, 2)))
    assert rep.stage == "worst_case" and rep.active_rows == (1,) and rep.modified
    assert rep.acc_m_s2[0] < 0.0                     # braking along -x
    assert rep.acc_m_s2[1] == pytest.approx(0.5)     # the projection keeps the rest


def test_polygon_wall_alongside_is_left_alone_and_never_crossed() -> None:
    """A 20 m wall 0.6 m beside the path: its enclosing circle (r = 10 m) would stop the
    robot; the polygon does not. Turned toward it, the robot stops short of it."""
    wall = np.array([[-10.0, -0.1], [10.0, -0.1], [10.0, 0.1], [-10.0, 0.1]])
    f = SafetyFilter(SafetyConfig(latency_s=0.0, margin_m=0.1), 2, V_MAX, A_MAX, R_ROB)
    q, v = np.array([0.0, 1.2]), np.array([2.0, 0.0])
    b = obstacle_boundary(q, np.zeros((1, 2)), np.zeros(1), (wall,), R_ROB)
    rep = f.filter(q, v, np.zeros(2), 0.05, b.clearance_m, b.normals, np.zeros((1, 2)))
    assert rep.stage == "nominal" and b.clearance_m[0] == pytest.approx(0.6)
    dt, gaps = 0.05, []
    q, v = np.array([0.0, 2.5]), np.array([0.0, -3.0])
    for _ in range(200):                   # the planner pushes into the wall at full speed
        b = obstacle_boundary(q, np.zeros((1, 2)), np.zeros(1), (wall,), R_ROB)
        gaps.append(float(b.clearance_m[0]))
        u0 = (np.array([0.0, -3.0]) - v) / dt
        u0 *= min(1.0, A_MAX / float(np.linalg.norm(u0))) if np.any(u0) else 1.0
        u = f.filter(q, v, u0, dt, b.clearance_m, b.normals, np.zeros((1, 2))).acc_m_s2
        q, v = q + v * dt + 0.5 * u * dt * dt, v + u * dt
    assert min(gaps) >= 0.1 - 1e-9          # never closer than D = margin_m
    assert gaps[-1] < 0.5                   # and it came close (from 2 m)


def test_geofence_keeps_the_robot_inside_and_reports_the_edge() -> None:
    fence = ((0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (0.0, 10.0))
    f = SafetyFilter(SafetyConfig(geofence=fence, latency_s=0.0, margin_m=0.2), 2, V_MAX,
                     A_MAX, R_ROB)
    q, v, dt = np.array([10.0, 5.0]), np.zeros(2), 0.05
    none = {"distance_m": np.zeros(0), "normal": np.zeros((0, 2)),
            "obs_vel_m_s": np.zeros((0, 2))}
    edges: set[str] = set()
    worst = math.inf
    for _ in range(300):                           # pushed out through the x = 20 edge
        rep = f.filter(q, v, np.array([A_MAX, 0.0]), dt, **none)
        edges.update(rep.boundaries_active)
        q, v = q + v * dt + 0.5 * rep.acc_m_s2 * dt ** 2, v + rep.acc_m_s2 * dt
        worst = min(worst, 20.0 - q[0] - R_ROB)
    assert edges == {"geofence[1]"}                # the edge from (20, 0) to (20, 10)
    assert worst >= 0.2 - 1e-9 and 20.0 - q[0] - R_ROB < 0.3


def test_altitude_floor_and_ceiling_in_ned() -> None:
    cfg = SafetyConfig(altitude_floor_m=2.0, altitude_ceiling_m=30.0, latency_s=0.0,
                       margin_m=0.0)
    f = SafetyFilter(cfg, 3, V_MAX, A_MAX, 0.0)
    none = {"distance_m": np.zeros(0), "normal": np.zeros((0, 3)),
            "obs_vel_m_s": np.zeros((0, 3))}
    dt = 0.05
    for push, name, check in ((A_MAX, "altitude_floor", lambda z: -z >= 2.0 - 1e-9),
                              (-A_MAX, "altitude_ceiling", lambda z: -z <= 30.0 + 1e-9)):
        q, v, seen = np.array([0.0, 0.0, -10.0]), np.zeros(3), set()
        for _ in range(400):           # +z is down in NED: push = +a_max dives to the floor
            rep = f.filter(q, v, np.array([0.0, 0.0, push]), dt, **none)
            seen.update(rep.boundaries_active)
            q, v = q + v * dt + 0.5 * rep.acc_m_s2 * dt ** 2, v + rep.acc_m_s2 * dt
            assert check(q[2])
        assert seen == {name}
