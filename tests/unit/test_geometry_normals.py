"""Outward normals, the vectorised boundary, polygon validation and segment distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.geometry import (
    closest_point_polygon,
    closest_point_sphere,
    obstacle_boundary,
    segment_polygon_distance,
    validate_polygon,
)

pytestmark = pytest.mark.unit

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
TRIANGLE = np.array([[-1.0, -1.0], [3.0, -0.5], [0.5, 2.5]])


def _signed_distance(q: np.ndarray, pos: np.ndarray, verts: np.ndarray | None,
                     radius: float) -> float:
    if verts is None:
        return float(np.linalg.norm(q - pos)) - radius
    return closest_point_polygon(q, pos, verts).signed_dist_m


def test_normals_hand_derived() -> None:
    # square [0, 2]^2: right of the edge x = 2 the normal is +x; at (3, 3) the corner's
    # direction (1, 1)/sqrt 2; inside at (0.5, 0.2) the nearest edge y = 0: normal -y
    for q, want in (([3.0, 1.0], [1.0, 0.0]), ([3.0, 3.0], [2 ** -0.5, 2 ** -0.5]),
                    ([0.5, 0.2], [0.0, -1.0]), ([2.0, 1.0], [1.0, 0.0])):
        res = closest_point_polygon(np.array(q), np.zeros(2), SQUARE)
        np.testing.assert_allclose(res.normal, want, atol=1e-15)
    # reversed winding: the same outward normals
    res = closest_point_polygon(np.array([2.0, 1.0]), np.zeros(2), SQUARE[::-1])
    np.testing.assert_allclose(res.normal, [1.0, 0.0], atol=1e-15)
    # a prism's normal is horizontal
    res = closest_point_polygon(np.array([3.0, 1.0, -7.0]), np.zeros(3), SQUARE)
    np.testing.assert_allclose(res.normal, [1.0, 0.0, 0.0])


@pytest.mark.parametrize("ndim", [2, 3])
def test_normals_are_the_gradient_of_the_signed_distance(ndim: int) -> None:
    """Central differences of the signed distance (spheres and prisms, inside and out)."""
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(200):
        q = rng.uniform(-3.0, 5.0, ndim)
        pos = rng.uniform(-1.0, 1.0, ndim)
        verts = [None, SQUARE, TRIANGLE][int(rng.integers(3))]
        radius = float(rng.uniform(0.1, 2.0))
        b = obstacle_boundary(q, pos[None, :], np.array([radius]),
                              None if verts is None else (verts,), 0.0)
        grad = np.array([(_signed_distance(q + h * e, pos, verts, radius)
                          - _signed_distance(q - h * e, pos, verts, radius)) / (2 * h)
                         for e in np.eye(ndim)])
        if abs(float(np.linalg.norm(grad)) - 1.0) > 1e-6:
            continue  # a kink (the medial axis inside a polygon): no gradient there
        np.testing.assert_allclose(b.normals[0], grad, atol=1e-6)
        assert b.clearance_m[0] == pytest.approx(_signed_distance(q, pos, verts, radius))


@pytest.mark.parametrize("ndim", [2, 3])
def test_vectorised_boundary_matches_the_single_functions(ndim: int) -> None:
    rng = np.random.default_rng(3)
    m = 40
    pos = rng.uniform(-10.0, 10.0, (m, ndim))
    radius = rng.uniform(0.0, 2.0, m)
    shapes = [None, SQUARE, TRIANGLE, TRIANGLE[::-1], SQUARE - 1.0]
    polys = tuple(shapes[int(k)] for k in rng.integers(len(shapes), size=m))
    for _ in range(20):
        q = rng.uniform(-10.0, 10.0, ndim)
        b = obstacle_boundary(q, pos, radius, polys, 0.4)
        pts, _ = closest_point_sphere(q, pos, radius)
        for i, verts in enumerate(polys):
            if verts is None:
                np.testing.assert_allclose(b.points[i], pts[i])
                want = np.linalg.norm(q - pos[i]) - radius[i] - 0.4
                assert b.clearance_m[i] == pytest.approx(want, abs=1e-12)
                assert b.inside[i] == (np.linalg.norm(q - pos[i]) < radius[i])
                continue
            res = closest_point_polygon(q, pos[i], verts)
            np.testing.assert_allclose(b.points[i], res.point, atol=1e-12)
            np.testing.assert_allclose(b.normals[i], res.normal, atol=1e-12)
            assert b.clearance_m[i] == pytest.approx(res.signed_dist_m - 0.4, abs=1e-12)
            assert b.inside[i] == res.inside
        np.testing.assert_allclose(np.linalg.norm(b.normals, axis=1), 1.0)


def test_sphere_centre_normal_is_plus_x() -> None:
    b = obstacle_boundary(np.zeros(3), np.zeros((1, 3)), np.array([1.0]), None, 0.0)
    np.testing.assert_array_equal(b.normals, [[1.0, 0.0, 0.0]])
    assert b.inside[0] and b.clearance_m[0] == -1.0


@pytest.mark.parametrize("verts", [SQUARE, SQUARE[::-1], TRIANGLE,
                                   [[math.cos(a), math.sin(a)] for a in np.arange(100) * 0.0628]])
def test_validate_polygon_accepts_convex(verts: object) -> None:
    out = validate_polygon(verts)
    np.testing.assert_array_equal(out, np.asarray(verts, dtype=float))
    assert out.dtype == np.float64


@pytest.mark.parametrize(("verts", "reason"), [
    ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], "not convex: vertex 2"),
    ([[math.cos(a), math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5],
     "self-intersecting"),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "not convex"),                    # bow tie
    ([[0, 0], [1, 1], [2, 2]], "all collinear"),
    ([[0, 0], [1, 0], [2, 0], [2, 2], [0, 2]], "vertex 1 .* collinear"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "vertices 1 and 2 are the same point"),
    ([[0, 0], [1, 0]], "v >= 3"),
    ([[0, 0], [1, 0], [math.nan, 1]], "finite"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], r"shape \(v, 2\)"),
    ([[0, 0], [1], [0, 1]], "pairs of numbers"),
    ("square", "pairs of numbers"),
])
def test_validate_polygon_refuses_with_the_reason(verts: object, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        validate_polygon(verts)


def _gap_to_polygon(points: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Oracle: distance (N,) from each point to a convex polygon, 0 inside (vectorised)."""
    start, edge = world, np.roll(world, -1, axis=0) - world
    rel = points[:, None, :] - start[None, :, :]                       # (N, E, 2)
    t = np.clip(np.einsum("nej,ej->ne", rel, edge) / np.einsum("ej,ej->e", edge, edge),
                0.0, 1.0)
    dist = np.linalg.norm(rel - t[..., None] * edge[None], axis=2).min(axis=1)
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    inside = np.all(cross > 0.0, axis=1) | np.all(cross < 0.0, axis=1)
    return np.where(inside, 0.0, dist)


def test_segment_polygon_distance_against_brute_force() -> None:
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    for _ in range(300):
        verts = [SQUARE, TRIANGLE][int(rng.integers(2))]
        pos = rng.uniform(-1.0, 1.0, 2)
        a, b = rng.uniform(-4.0, 6.0, 2), rng.uniform(-4.0, 6.0, 2)
        brute = float(_gap_to_polygon(a + t * (b - a), verts + pos).min())
        got = segment_polygon_distance(a, b, pos, verts)
        # exact, and the samples (spacing <= 3.5e-3 m) come within 3.5e-3 of it
        assert got <= brute + 1e-12
        assert brute - got <= 3.5e-3
    # through the middle: 0; 3-D points use x, y only
    assert segment_polygon_distance(np.array([-1.0, 1.0, 5.0]), np.array([3.0, 1.0, -5.0]),
                                    np.zeros(2), SQUARE) == 0.0
    # collinear with an edge line but beyond it: the gap to the corner
    assert segment_polygon_distance(np.array([3.0, 0.0]), np.array([5.0, 0.0]), np.zeros(2),
                                    SQUARE) == pytest.approx(1.0)
