"""The visibility-graph search against brute force, and the grown polygons' containment.

Random worlds of convex polygons and circles (hypothesis): the A* path of
:func:`apf_mav.core.visibility.shortest_path` has the length of the shortest path found by
Dijkstra over the complete visibility graph built pair by pair, and every leg of it is
clear of every grown polygon (checked by sampling points along it against the exact
distance to the shapes). The grown polygons contain every point within the growth of a
shape's boundary (they circumscribe the Minkowski sum).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from apf_mav.core.geometry import polygon_surface_distance
from apf_mav.core.visibility import blocked_by, build_map, inside, shortest_path

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def world(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, tuple, float]:
    """1-5 obstacles in [-8, 8]^2: circles or regular convex polygons."""
    m = draw(st.integers(1, 5))
    pos = np.array([[draw(st.floats(-8, 8)), draw(st.floats(-8, 8))] for _ in range(m)])
    radius = np.array([draw(st.floats(0.3, 2.0)) for _ in range(m)])
    polys = []
    for i in range(m):
        if draw(st.booleans()):
            k = draw(st.integers(3, 6))
            ph = draw(st.floats(0.0, 1.0))
            ang = ph + 2 * math.pi * np.arange(k) / k
            polys.append(radius[i] * np.stack([np.cos(ang), np.sin(ang)], axis=1))
        else:
            polys.append(None)
    grow = draw(st.floats(0.0, 1.0))
    return pos, radius, tuple(polys), grow


def brute_length(start: np.ndarray, goal: np.ndarray, w) -> float:
    """Dijkstra over the complete visibility graph (every pair tested)."""
    keep = ~np.any(inside(w.vertices, w.normals, w.soft), axis=1)
    nodes = np.vstack([start[None], goal[None], w.vertices[keep]])
    n = nodes.shape[0]
    a = np.repeat(nodes, n, axis=0)
    b = np.tile(nodes, (n, 1))
    free = ~np.any(blocked_by(a, b, w.normals, w.soft), axis=1).reshape(n, n)
    dist = np.where(free, np.linalg.norm(nodes[:, None] - nodes[None], axis=2), np.inf)
    best = np.full(n, np.inf)
    best[0] = 0.0
    done = np.zeros(n, bool)
    for _ in range(n):
        u = int(np.argmin(np.where(done, np.inf, best)))
        if not math.isfinite(best[u]):
            break
        done[u] = True
        best = np.minimum(best, best[u] + dist[u])
    return float(best[1])


def clearance_to_shapes(p: np.ndarray, pos, radius, polys) -> float:
    out = math.inf
    for i in range(len(radius)):
        if polys[i] is None:
            out = min(out, float(np.linalg.norm(p - pos[i])) - radius[i])
        else:
            out = min(out, polygon_surface_distance(p, pos[i], polys[i], 0.0))
    return out


@SETTINGS
@given(w=world(), sx=st.floats(-10, 10), sy=st.floats(-10, 10), gx=st.floats(-10, 10),
       gy=st.floats(-10, 10))
def test_a_star_finds_the_brute_force_shortest_path_and_it_keeps_the_growth(
        w, sx: float, sy: float, gx: float, gy: float) -> None:
    pos, radius, polys, grow = w
    start, goal = np.array([sx, sy]), np.array([gx, gy])
    world_map = build_map(None, pos, np.zeros_like(pos), radius, polys, np.arange(len(radius)),
                          grow, grow, 8)
    # start and goal outside every grown polygon (the planner relaxes them otherwise)
    assume(not np.any(inside(np.vstack([start, goal]), world_map.normals, world_map.soft)))
    res = shortest_path(start, goal, world_map, max_expansions=10_000)
    want = brute_length(start, goal, world_map)
    if not math.isfinite(want):
        assert not res.found
        return
    assert res.found
    pts = np.vstack([start[None], res.corners])
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    assert length == pytest.approx(want, rel=1e-9, abs=1e-9)
    for a, b in itertools.pairwise(pts):
        for s in np.linspace(0.0, 1.0, 25):
            assert clearance_to_shapes(a + s * (b - a), pos, radius, polys) >= grow - 1e-6


@SETTINGS
@given(w=world(), ang=st.floats(0.0, 2.0 * math.pi), frac=st.floats(0.0, 1.0))
def test_grown_polygons_contain_the_grown_shapes(w, ang: float, frac: float) -> None:
    pos, radius, polys, grow = w
    world_map = build_map(None, pos, np.zeros_like(pos), radius, polys, np.arange(len(radius)),
                          grow, 0.0, 8)
    for i in range(len(radius)):
        # a point within `grow` of shape i's boundary, along a ray from its centre
        d = np.array([math.cos(ang), math.sin(ang)])
        if polys[i] is None:
            p = pos[i] + (radius[i] + frac * grow) * d
        else:
            lo, hi = 0.0, 10.0 * radius[i] + 10.0
            for _ in range(60):      # the ray's exit from the shape grown by frac * grow
                mid = 0.5 * (lo + hi)
                if polygon_surface_distance(pos[i] + mid * d, pos[i], polys[i], 0.0) < \
                        frac * grow:
                    lo = mid
                else:
                    hi = mid
            p = pos[i] + lo * d
        r = int(np.flatnonzero(world_map.source == i)[0])
        row = world_map.normals[r] @ p - world_map.soft[r]
        assert np.all(row <= 1e-6), (i, row)
