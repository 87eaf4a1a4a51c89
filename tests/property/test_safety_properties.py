"""The safety filter's invariant, in discrete time, against an obstacle doing its worst.

Random states inside the filter's assumptions (the barrier H >= 0 now, obstacles slower
than the robot's speed limit, |a_o| <= A_o): after the filtered command is held for one
tick (the vehicle follows it: a double integrator), and whatever the obstacle does
within |a_o| <= A_o (constant or switching accelerations in several directions), the
barrier recomputed from the exact next state is still >= 0. 2-D and 3-D, spheres and
polygon prisms, with and without latency. Plus: outputs always finite and within the
limits, for any input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from apf_mav.core.geometry import obstacle_boundary
from apf_mav.core.safety import SafetyConfig, SafetyFilter
from apf_mav.core.safety_rows import braking_barrier

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True)
A_MAX, V_MAX, R_ROB = 3.0, 4.0, 0.5
WALL = np.array([[-0.2, -2.0], [0.2, -2.0], [0.2, 2.0], [-0.2, 2.0]])
PENTAGON = np.array([[math.cos(a), math.sin(a)] for a in np.arange(5) * 2 * math.pi / 5])


def unit(rng: np.random.Generator, n: int) -> np.ndarray:
    x = rng.normal(size=n)
    return x / np.linalg.norm(x)


def obstacle_moves(rng: np.random.Generator, normal: np.ndarray, a_o: float,
                   dt: float) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Accelerations of the obstacle over one tick, |a| <= a_o: a switch at time s from a1
    to a2. Straight at the robot (along the outward normal), away, sideways, random."""
    n = normal.shape[0]
    side = unit(rng, n)
    side -= (side @ normal) * normal
    side = side / max(float(np.linalg.norm(side)), 1e-12)
    dirs = [normal, -normal, side, unit(rng, n), unit(rng, n)]
    out = [(dt, a_o * d, a_o * d) for d in dirs]
    for _ in range(3):
        out.append((float(rng.uniform(0.0, dt)), a_o * unit(rng, n), a_o * unit(rng, n)))
    return out


def step_obstacle(pos: np.ndarray, vel: np.ndarray, switch: float, a1: np.ndarray,
                  a2: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    p1 = pos + vel * switch + 0.5 * a1 * switch ** 2
    v1 = vel + a1 * switch
    rest = dt - switch
    return p1 + v1 * rest + 0.5 * a2 * rest ** 2, v1 + a2 * rest


def barrier(cfg: SafetyConfig, q: np.ndarray, v: np.ndarray, pos: np.ndarray,
            vel: np.ndarray, radius: float, verts: np.ndarray | None) -> float:
    b = obstacle_boundary(q, pos[None, :], np.array([radius]),
                          None if verts is None else (verts,), R_ROB)
    rate = float(b.normals[0] @ (v - vel))
    return float(braking_barrier(b.clearance_m, np.array([rate]), cfg.margin_m,
                                 cfg.obstacle_accel_bound_m_s2,
                                 (1 - cfg.control_margin) * A_MAX, A_MAX, cfg.latency_s)[0])


@st.composite
def scene(draw: st.DrawFn) -> dict:
    ndim = draw(st.sampled_from([2, 3]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = draw(st.sampled_from(["sphere", "wall", "pentagon"]))
    return {
        "ndim": ndim, "rng": rng, "shape": shape,
        "dt": draw(st.sampled_from([0.02, 0.05, 0.1, 0.3])),
        "latency": draw(st.sampled_from([0.0, 0.1])),
        "dist": draw(st.floats(0.0, 6.0)),
        "speed": draw(st.floats(0.0, 0.95 * V_MAX)),
        "obs_speed": draw(st.floats(0.0, 0.9 * V_MAX)),
        "radius": draw(st.floats(0.1, 2.0)),
        "tight": draw(st.none() | st.floats(0.0, 0.3)),   # place it so that H0 = this
    }


def build(s: dict) -> tuple[SafetyConfig, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            float, np.ndarray | None, np.ndarray]:
    n, rng = s["ndim"], s["rng"]
    cfg = SafetyConfig(latency_s=s["latency"])
    q = np.zeros(n)
    verts = {"sphere": None, "wall": WALL, "pentagon": PENTAGON}[s["shape"]]
    radius = s["radius"] if verts is None else 0.0
    extent = radius if verts is None else 1.0
    pos = unit(rng, n) * (R_ROB + extent + s["dist"] + 0.05)
    v = unit(rng, n) * s["speed"]
    vel = unit(rng, n) * s["obs_speed"]
    u0 = unit(rng, n) * rng.uniform(0.0, 2.0 * A_MAX)
    if s["tight"] is not None:  # move it along its normal to the gap where H0 = tight
        b = obstacle_boundary(q, pos[None, :], np.array([radius]),
                              None if verts is None else (verts,), R_ROB)
        nrm, rate = b.normals[0], float(b.normals[0] @ (v - vel))
        a_o, tau = cfg.obstacle_accel_bound_m_s2, cfg.latency_s
        a_p = (1 - cfg.control_margin) * A_MAX - a_o
        root = s["tight"] - rate + (A_MAX + a_o) * tau       # = sqrt(2 a' s), s >= 0
        if root >= 0.0:
            gap = (root * root / (2 * a_p) - rate * tau + 0.5 * (A_MAX + a_o) * tau * tau
                   + cfg.margin_m)
            pos = pos - nrm * (gap - float(b.clearance_m[0]))
    return cfg, q, v, pos, vel, radius, verts, u0


@SETTINGS
@given(s=scene())
def test_the_barrier_stays_nonnegative_one_tick_later(s: dict) -> None:
    cfg, q, v, pos, vel, radius, verts, u0 = build(s)
    dt, n = s["dt"], s["ndim"]
    b = obstacle_boundary(q, pos[None, :], np.array([radius]),
                          None if verts is None else (verts,), R_ROB)
    h0 = barrier(cfg, q, v, pos, vel, radius, verts)
    assume(h0 >= 0.0 and b.clearance_m[0] > 0.0)
    filt = SafetyFilter(cfg, n, V_MAX, A_MAX, R_ROB)
    rep = filt.filter(q, v, u0, dt, b.clearance_m, b.normals, vel[None, :])
    assert rep.min_barrier == pytest.approx(h0, abs=1e-9)
    # one obstacle inside the assumptions: a command always exists (docs/safety.md, 3.5)
    assert not rep.infeasible and not rep.fallback
    u = rep.acc_m_s2
    assert np.linalg.norm(u) <= A_MAX * (1 + 1e-12)
    assert np.linalg.norm(v + u * dt) <= V_MAX * (1 + 1e-12)
    q1, v1 = q + v * dt + 0.5 * u * dt * dt, v + u * dt          # the vehicle follows
    for switch, a1, a2 in obstacle_moves(s["rng"], b.normals[0],
                                         cfg.obstacle_accel_bound_m_s2, dt):
        pos1, vel1 = step_obstacle(pos, vel, switch, a1, a2, dt)
        h1 = barrier(cfg, q1, v1, pos1, vel1, radius, verts)
        assert h1 >= -1e-9, (h0, h1, rep.stage)
        if b.clearance_m[0] < cfg.margin_m:
            continue  # it starts inside D, receding (H >= 0): only H is promised
        for t in np.linspace(0.0, dt, 13)[1:]:                    # and between the ticks
            pos_t, _ = step_obstacle(pos, vel, min(switch, t), a1, a2, t)
            gap = obstacle_boundary(q + v * t + 0.5 * u * t * t, pos_t[None, :],
                                    np.array([radius]), None if verts is None else (verts,),
                                    R_ROB).clearance_m[0]
            assert gap >= cfg.margin_m - 1e-9


@SETTINGS
@given(s=scene(), extra=st.integers(1, 4))
def test_with_several_obstacles_every_row_holds_when_feasible(s: dict, extra: int) -> None:
    """No joint guarantee (the QP may be infeasible: then the fallback, counted), but when
    the filter reports a feasible tick, every obstacle's barrier that was >= 0 stays so."""
    cfg, q, v, pos, vel, radius, verts, u0 = build(s)
    n, dt, rng = s["ndim"], s["dt"], s["rng"]
    pos_all = np.vstack([pos] + [unit(rng, n) * rng.uniform(1.2, 6.0) for _ in range(extra)])
    vel_all = np.vstack([vel] + [unit(rng, n) * rng.uniform(0.0, 0.9 * V_MAX)
                                 for _ in range(extra)])
    radii = np.concatenate([[radius], rng.uniform(0.1, 0.6, extra)])
    shapes = (verts,) + (None,) * extra
    b = obstacle_boundary(q, pos_all, radii, shapes, R_ROB)
    assume(np.all(b.clearance_m > 0.0))
    filt = SafetyFilter(cfg, n, V_MAX, A_MAX, R_ROB)
    rep = filt.filter(q, v, u0, dt, b.clearance_m, b.normals, vel_all)
    assert rep.fallback == rep.infeasible
    if rep.infeasible:
        return
    u = rep.acc_m_s2
    q1, v1 = q + v * dt + 0.5 * u * dt * dt, v + u * dt
    for i in range(extra + 1):
        h0 = barrier(cfg, q, v, pos_all[i], vel_all[i], radii[i], shapes[i])
        if h0 < 0.0:
            continue
        for switch, a1, a2 in obstacle_moves(rng, b.normals[i],
                                             cfg.obstacle_accel_bound_m_s2, dt)[:5]:
            pos1, vel1 = step_obstacle(pos_all[i], vel_all[i], switch, a1, a2, dt)
            assert barrier(cfg, q1, v1, pos1, vel1, radii[i], shapes[i]) >= -1e-9


finite = st.floats(-1e3, 1e3)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(ndim=st.sampled_from([2, 3]), seed=st.integers(0, 2**32 - 1), m=st.integers(0, 6),
       speed=st.floats(0.0, 20.0), nominal=st.floats(0.0, 1e6), dt=st.floats(1e-3, 2.0),
       geofence=st.booleans())
def test_outputs_are_finite_and_within_the_limits_for_any_input(
        ndim: int, seed: int, m: int, speed: float, nominal: float, dt: float,
        geofence: bool) -> None:
    rng = np.random.default_rng(seed)
    fence = ((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)) if geofence else ()
    cfg = SafetyConfig(geofence=fence, altitude_floor_m=1.0 if ndim == 3 else None)
    filt = SafetyFilter(cfg, ndim, V_MAX, A_MAX, R_ROB)
    q = rng.uniform(-10.0, 10.0, ndim)     # maybe outside the fence or below the floor
    v = unit(rng, ndim) * speed            # maybe beyond the speed limit
    pos = q + rng.uniform(-3.0, 3.0, (m, ndim))
    b = obstacle_boundary(q, pos, rng.uniform(0.0, 2.0, m), None, R_ROB)  # maybe inside
    vel = rng.uniform(-10.0, 10.0, (m, ndim))
    acc = rng.uniform(-10.0, 10.0, (m, ndim))
    rep = filt.filter(q, v, unit(rng, ndim) * nominal, dt, b.clearance_m, b.normals, vel,
                      acc, rng.uniform(0.0, 1.0, m))
    u = rep.acc_m_s2
    assert np.all(np.isfinite(u))
    assert np.linalg.norm(u) <= A_MAX * (1 + 1e-12)
    limit = max(V_MAX, speed - 0.5 * A_MAX * dt)
    assert np.linalg.norm(v + u * dt) <= limit * (1 + 1e-12) + 1e-12
    assert rep.fallback == rep.infeasible
    assert rep.infeasible_ticks == int(rep.infeasible) and rep.ticks == 1
