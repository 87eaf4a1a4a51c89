"""Closest boundary points and surface distances: spheres, circles, convex polygons, prisms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.geometry import (
    closest_point_polygon,
    closest_point_sphere,
    is_convex,
    polygon_surface_distance,
    surface_distance,
)

pytestmark = pytest.mark.unit

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
TRIANGLE = np.array([[-1.0, -1.0], [3.0, -0.5], [0.5, 2.5]])


def test_sphere_hand_derived_2d_and_point_obstacle() -> None:
    # q = 0; circle centre (3, 4) radius 1: ||q - c|| = 5, point = c - 0.2 (3, 4) = (2.4, 3.2).
    pts, dist = closest_point_sphere(np.zeros(2), np.array([[3.0, 4.0], [1.0, 1.0]]),
                                     np.array([1.0, 0.0]))
    np.testing.assert_allclose(pts, [[2.4, 3.2], [1.0, 1.0]], rtol=1e-14)
    np.testing.assert_allclose(dist, [5.0, math.sqrt(2.0)], rtol=1e-14)
    # surface distance for a robot of radius 0.5: 5 - 1 - 0.5 and sqrt2 - 0 - 0.5
    np.testing.assert_allclose(
        surface_distance(np.zeros(2), [[3.0, 4.0], [1.0, 1.0]], [1.0, 0.0], 0.5),
        [3.5, math.sqrt(2.0) - 0.5], rtol=1e-14)


def test_sphere_query_inside_and_at_centre() -> None:
    c, r = np.array([[0.0, 0.0, 0.0]]), np.array([2.0])
    pts, dist = closest_point_sphere(np.array([0.0, 0.0, 0.5]), c, r)
    np.testing.assert_allclose(pts, [[0.0, 0.0, 2.0]])
    assert dist[0] == 0.5  # inside: center_dist < radius
    np.testing.assert_allclose(surface_distance([0.0, 0.0, 0.5], c, r, 0.3), [0.5 - 2.0 - 0.3])
    # exactly at the centre: every boundary point is nearest; deterministic +x choice
    pts, dist = closest_point_sphere(np.zeros(3), c, r)
    np.testing.assert_allclose(pts, [[2.0, 0.0, 0.0]])
    assert dist[0] == 0.0


@pytest.mark.parametrize("ndim", [2, 3])
def test_sphere_against_brute_force(ndim: int) -> None:
    rng = np.random.default_rng(3)
    if ndim == 2:
        th = np.linspace(0.0, 2 * math.pi, 200_001)
        dirs = np.stack([np.cos(th), np.sin(th)], axis=1)
    else:  # Fibonacci sphere, ~200k points: spacing ~ sqrt(4 pi / N) ~ 8e-3 rad
        k = np.arange(200_000) + 0.5
        phi, z = math.pi * (1 + 5**0.5) * k, 1 - 2 * k / 200_000
        rr = np.sqrt(1 - z * z)
        dirs = np.stack([rr * np.cos(phi), rr * np.sin(phi), z], axis=1)
    for _ in range(12):
        q = rng.uniform(-5, 5, ndim)
        centers, radii = rng.uniform(-5, 5, (3, ndim)), rng.uniform(0.1, 3.0, 3)
        pts, dist = closest_point_sphere(q, centers, radii)
        np.testing.assert_allclose(dist, np.linalg.norm(q - centers, axis=1), rtol=1e-14)
        for c, r, p in zip(centers, radii, pts, strict=True):
            boundary = c + r * dirs
            d = np.linalg.norm(boundary - q, axis=1)
            best = boundary[np.argmin(d)]
            assert np.linalg.norm(p - q) <= d.min() + 1e-12
            assert abs(np.linalg.norm(p - c) - r) < 1e-12
            tol = 4e-5 * r if ndim == 2 else 2e-2 * r
            assert np.linalg.norm(p - best) < tol


def _boundary_samples(verts: np.ndarray, per_edge: int = 20_000) -> np.ndarray:
    t = np.linspace(0.0, 1.0, per_edge)[:, None]
    nxt = np.roll(verts, -1, axis=0)
    return np.concatenate([a + t * (b - a) for a, b in zip(verts, nxt, strict=True)])


def _inside_by_areas(p: np.ndarray, verts: np.ndarray) -> bool:
    """Oracle: p strictly inside a convex polygon iff the triangles (p, v_i, v_i+1) tile it
    with none degenerate."""
    nxt = np.roll(verts, -1, axis=0)
    areas = 0.5 * np.abs((verts[:, 0] - p[0]) * (nxt[:, 1] - p[1])
                         - (nxt[:, 0] - p[0]) * (verts[:, 1] - p[1]))
    x, y = verts[:, 0], verts[:, 1]
    total = 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
    return bool(abs(areas.sum() - total) < 1e-9 * total and np.all(areas > 1e-12))


@pytest.mark.parametrize("verts", [SQUARE, TRIANGLE, TRIANGLE[::-1]])
def test_polygon_against_brute_force_inside_and_outside(verts: np.ndarray) -> None:
    rng = np.random.default_rng(11)
    pos = np.array([1.5, -2.0])
    world = verts + pos
    boundary = _boundary_samples(world)
    n_inside = 0
    for _ in range(200):
        q = pos + rng.uniform(-3.0, 4.0, 2)
        res = closest_point_polygon(q, pos, verts)
        d = np.linalg.norm(boundary - q, axis=1)
        # exact: no sample is nearer; samples (spacing <= 2.5e-4) come within 2e-4 of it
        assert abs(res.signed_dist_m) <= d.min() + 1e-12
        assert d.min() - abs(res.signed_dist_m) < 2e-4
        # the point is on the boundary and at the reported distance (ties: any nearest)
        assert np.min(np.linalg.norm(boundary - res.point, axis=1)) < 2e-4
        assert np.linalg.norm(q - res.point) == pytest.approx(abs(res.signed_dist_m), abs=1e-12)
        assert res.inside == _inside_by_areas(q, world)
        assert (res.signed_dist_m < 0) == res.inside
        n_inside += res.inside
    assert 10 < n_inside < 190  # both sides were exercised


def test_polygon_hand_derived_inside_and_outside() -> None:
    # Square [0, 2]^2: (0.5, 0.2) inside, nearest edge y = 0 at (0.5, 0), signed -0.2.
    r = closest_point_polygon(np.array([0.5, 0.2]), np.zeros(2), SQUARE)
    assert r.inside and r.signed_dist_m == pytest.approx(-0.2)
    np.testing.assert_allclose(r.point, [0.5, 0.0])
    # (3, 3): outside, nearest the corner (2, 2), distance sqrt 2.
    r = closest_point_polygon(np.array([3.0, 3.0]), np.zeros(2), SQUARE)
    assert not r.inside and r.signed_dist_m == pytest.approx(math.sqrt(2.0))
    np.testing.assert_allclose(r.point, [2.0, 2.0])
    # On the boundary: distance 0, not inside.
    r = closest_point_polygon(np.array([2.0, 1.0]), np.zeros(2), SQUARE)
    assert not r.inside and r.signed_dist_m == 0.0
    # robot radius 0.5 at (3, 1): 1 - 0.5; at (1, 1) inside: -1 - 0.5
    assert polygon_surface_distance(np.array([3.0, 1.0]), np.zeros(2), SQUARE, 0.5) == 0.5
    assert polygon_surface_distance(np.array([1.0, 1.0]), np.zeros(2), SQUARE, 0.5) == -1.5


def test_prism_3d_keeps_query_height() -> None:
    # Vertical prism over the square, position (10, 0, -5) (z of the position is ignored).
    pos = np.array([10.0, 0.0, -5.0])
    r = closest_point_polygon(np.array([13.0, 1.0, -42.0]), pos, SQUARE)
    np.testing.assert_allclose(r.point, [12.0, 1.0, -42.0])
    assert r.signed_dist_m == pytest.approx(1.0) and not r.inside
    r = closest_point_polygon(np.array([11.0, 0.5, 7.0]), pos[:2], SQUARE)
    np.testing.assert_allclose(r.point, [11.0, 0.0, 7.0])
    assert r.inside and r.signed_dist_m == pytest.approx(-0.5)
    # 3-D brute force against the 2-D answer at random heights
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = np.concatenate([rng.uniform(8.0, 14.0, 2), rng.uniform(-50, 50, 1)])
        r3 = closest_point_polygon(q, pos, TRIANGLE)
        r2 = closest_point_polygon(q[:2], pos[:2], TRIANGLE)
        np.testing.assert_array_equal(r3.point[:2], r2.point)
        assert r3.point[2] == q[2] and r3.signed_dist_m == r2.signed_dist_m


def test_is_convex() -> None:
    assert is_convex(SQUARE) and is_convex(SQUARE[::-1]) and is_convex(TRIANGLE)
    assert is_convex([[0, 0], [1, 0], [2, 0], [2, 2], [0, 2]])       # collinear vertex ok
    assert not is_convex([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]])  # concave notch
    star = [[math.cos(a), math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5]
    assert not is_convex(star)                                        # pentagram
    assert not is_convex([[0, 0], [1, 1], [2, 2]])                    # zero area
    assert not is_convex([[0, 0], [1, 0], [1, 0], [0, 1]])            # repeated vertex
    assert not is_convex([[0, 0], [1, 0]])                            # too few
    assert not is_convex([[0, 0], [1, 0], [math.nan, 1]])             # not finite
    assert not is_convex([[0, 0], [1, 1], [1, 0], [0, 1]])            # bow tie


def test_input_validation() -> None:
    with pytest.raises(ValueError, match="radii"):
        closest_point_sphere(np.zeros(2), np.zeros((2, 2)), np.array([1.0]))
    with pytest.raises(ValueError, match="radii"):
        closest_point_sphere(np.zeros(2), np.zeros((1, 2)), np.array([-1.0]))
    with pytest.raises(ValueError, match="vertices"):
        closest_point_polygon(np.zeros(2), np.zeros(2), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="q must be 2-D or 3-D"):
        closest_point_polygon(np.zeros(4), np.zeros(2), SQUARE)
