"""Closest boundary points against brute force over random spheres and convex polygons."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from apf_mav.core.geometry import (
    closest_point_polygon,
    closest_point_sphere,
    is_convex,
    polygon_surface_distance,
    surface_distance,
)

pytestmark = pytest.mark.property

SETTINGS = settings(max_examples=100, deadline=None, derandomize=True)
Array = np.ndarray


@st.composite
def convex_polygon(draw: st.DrawFn) -> Array:
    """3-12 vertices on a random ellipse at increasing angles: convex, either winding."""
    k = draw(st.integers(3, 12))
    gaps = np.array(draw(st.lists(st.floats(0.1, 1.0), min_size=k, max_size=k)))
    angles = draw(st.floats(0.0, 6.3)) + np.cumsum(gaps) * (2 * np.pi / gaps.sum())
    a, b, rot = draw(st.floats(0.3, 5.0)), draw(st.floats(0.3, 5.0)), draw(st.floats(0, 3.2))
    pts = np.stack([a * np.cos(angles), b * np.sin(angles)], axis=1)
    c, s_ = np.cos(rot), np.sin(rot)
    pts = pts @ np.array([[c, s_], [-s_, c]]) + draw(
        hnp.arrays(np.float64, 2, elements=st.floats(-3.0, 3.0)))
    return pts[::-1] if draw(st.booleans()) else pts


def dense_boundary(verts: Array, spacing: float = 2e-3) -> Array:
    nxt = np.roll(verts, -1, axis=0)
    parts = []
    for a, b in zip(verts, nxt, strict=True):
        k = int(np.linalg.norm(b - a) / spacing) + 2  # sample spacing < spacing
        parts.append(a + np.linspace(0.0, 1.0, k)[:, None] * (b - a))
    return np.concatenate(parts)


def inside_by_areas(p: Array, verts: Array) -> bool | None:
    """Strictly inside iff the fan of triangles from p tiles the polygon with none
    degenerate; None when p is within 1e-9 of the boundary (undecidable by this oracle)."""
    nxt = np.roll(verts, -1, axis=0)
    areas = 0.5 * np.abs((verts[:, 0] - p[0]) * (nxt[:, 1] - p[1])
                         - (nxt[:, 0] - p[0]) * (verts[:, 1] - p[1]))
    x, y = verts[:, 0], verts[:, 1]
    total = 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
    if np.min(areas) < 1e-9:
        return None
    return bool(abs(areas.sum() - total) < 1e-9 * total)


@SETTINGS
@given(verts=convex_polygon(), pos=hnp.arrays(np.float64, 2, elements=st.floats(-20, 20)),
       off=hnp.arrays(np.float64, 2, elements=st.floats(-8.0, 8.0)),
       z=st.none() | st.floats(-100.0, 100.0), r_rob=st.floats(0.0, 2.0))
def test_polygon_closest_point_matches_brute_force(verts: Array, pos: Array, off: Array,
                                                   z: float | None, r_rob: float) -> None:
    assert is_convex(verts)
    q = pos + off if z is None else np.array([*(pos + off), z])
    res = closest_point_polygon(q, pos, verts)
    boundary = dense_boundary(verts + pos)
    d = np.linalg.norm(boundary - q[:2], axis=1)
    # exact: no sample nearer; the samples (spacing 2e-3) come within 1e-3 of it
    assert abs(res.signed_dist_m) <= d.min() + 1e-9
    assert d.min() - abs(res.signed_dist_m) <= 1e-3
    assert np.min(np.linalg.norm(boundary - res.point[:2], axis=1)) <= 1e-3  # on the boundary
    assert np.linalg.norm(q[:2] - res.point[:2]) == pytest.approx(abs(res.signed_dist_m),
                                                                  abs=1e-9)
    if z is not None:
        assert res.point[2] == z  # prism: same height
    oracle = inside_by_areas(q[:2], verts + pos)
    if oracle is not None:
        assert res.inside == oracle
    assert (res.signed_dist_m < 0.0) == res.inside
    assert polygon_surface_distance(q, pos, verts, r_rob) == res.signed_dist_m - r_rob


@SETTINGS
@given(verts=convex_polygon(), t=st.floats(0.05, 0.95), depth=st.floats(0.05, 0.95))
def test_notched_polygon_is_not_convex(verts: Array, t: float, depth: float) -> None:
    # Insert a vertex between two hull vertices, pushed inward toward the centroid:
    # a reflex vertex, so the polygon is concave.
    a, b = verts[0], verts[1]
    mid = a + t * (b - a)
    notch = mid + depth * (verts.mean(axis=0) - mid)
    concave = np.vstack([verts[:1], notch, verts[1:]])
    assert not is_convex(concave)


@SETTINGS
@given(ndim=st.sampled_from([2, 3]), data=st.data())
def test_sphere_closest_point_is_nearest_boundary_point(ndim: int, data: st.DataObject) -> None:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    q = data.draw(hnp.arrays(np.float64, ndim, elements=st.floats(-10, 10)))
    m = data.draw(st.integers(1, 4))
    centers = data.draw(hnp.arrays(np.float64, (m, ndim), elements=st.floats(-10, 10)))
    radii = data.draw(hnp.arrays(np.float64, m, elements=st.floats(0.0, 5.0)))
    pts, dist = closest_point_sphere(q, centers, radii)
    # math.dist scales like hypot: np.linalg.norm underflows to 0 for |q - c| ~ 1e-190
    np.testing.assert_allclose(dist, [math.dist(q, c) for c in centers], rtol=1e-14)
    np.testing.assert_allclose(surface_distance(q, centers, radii, 0.25), dist - radii - 0.25)
    dirs = rng.normal(size=(4000, ndim))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for c, r, p in zip(centers, radii, pts, strict=True):
        assert np.linalg.norm(p - c) == pytest.approx(r, abs=1e-12)
        samples = c + r * dirs
        assert np.linalg.norm(q - p) <= np.min(np.linalg.norm(samples - q, axis=1)) + 1e-12
        # and it is |dist - r| away (nearest point of a sphere)
        assert np.linalg.norm(q - p) == pytest.approx(abs(np.linalg.norm(q - c) - r),
                                                      abs=1e-12)
