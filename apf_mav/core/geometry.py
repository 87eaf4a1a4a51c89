"""Closest boundary points and surface distances: spheres/circles and convex polygons.

Pure numpy; 2-D and 3-D. In 3-D a polygon is a vertical prism of infinite height (its
cross-section in the x-y plane is the polygon), so its closest point has the query's z.
The robot is a disc/sphere of radius ``R_rob``; the surface distance is the gap between
its surface and the obstacle's (negative when they overlap). These feed eq. (19)'s
``q_obs`` (closest boundary point) and ``rho_obs - R_rob``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.field import as_radius, as_rows, as_vector, norm_rows, relative, unit_rows

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PolygonClosest:
    """The nearest boundary point of a convex polygon (prism) to a query point.

    Attributes
    ----------
    point : array (n,)
        Closest boundary point, m (in 3-D its z is the query's z).
    signed_dist_m : float
        Distance from the query to the boundary, negative when the query is inside.
    inside : bool
        True when the query is strictly inside the polygon.
    """

    point: Array
    signed_dist_m: float
    inside: bool


def closest_point_sphere(q: Array, centers: Array, radii: Array) -> tuple[Array, Array]:
    """Closest boundary point of each sphere/circle to ``q``.

    Parameters
    ----------
    q : array (n,)
        Query point (robot centre), m.
    centers : array (m, n)
        Sphere/circle centres, m.
    radii : array (m,)
        Radii, m, >= 0 (0 = a point obstacle: the point itself).

    Returns
    -------
    points : array (m, n)
        ``c + r (q - c)/||q - c||``; when ``q`` is at a centre, the point along +x
        (a deterministic choice: every boundary point is equally near).
    center_dist : array (m,)
        ``||q - c||``. The signed boundary distance is ``center_dist - radii``
        (negative inside).
    """
    q = as_vector(q, "q")
    n = q.shape[0]
    c = as_rows(centers, "centers", n)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if r.shape[0] != c.shape[0] or not np.all(np.isfinite(r)) or np.any(r < 0.0):
        raise ValueError(f"radii must be {c.shape[0]} finite values >= 0, got {radii!r}")
    return closest_point_sphere_unchecked(q, c, r)


def closest_point_sphere_unchecked(q: Array, c: Array, r: Array) -> tuple[Array, Array]:
    """:func:`closest_point_sphere` for trusted inputs (finite, shapes (n,), (m, n), (m,))."""
    d = relative(q[None, :], c)
    dist = norm_rows(d)
    u = unit_rows(d, dist)
    u[dist == 0.0, 0] = 1.0
    return c + r[:, None] * u, dist


def surface_distance(q: Array, centers: Array, radii: Array, r_rob: float) -> Array:
    """Gap between a robot disc/sphere of radius ``r_rob`` at ``q`` and each sphere, (m,).

    ``||q - c|| - r - r_rob``, m; negative when they overlap.
    """
    _, dist = closest_point_sphere(q, centers, radii)
    return dist - np.asarray(radii, dtype=np.float64).reshape(-1) - as_radius(r_rob, "r_rob")


def _edges(verts: Array) -> tuple[Array, Array]:
    return verts, np.roll(verts, -1, axis=0) - verts


def _signed_area(verts: Array) -> float:
    x, y = verts[:, 0], verts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _as_polygon(vertices: object) -> Array:
    verts = np.asarray(vertices, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
        raise ValueError(f"vertices must have shape (v, 2) with v >= 3, got {verts.shape}")
    if not np.all(np.isfinite(verts)):
        raise ValueError("vertices must be finite")
    return verts


def closest_point_polygon(q: Array, position: Array, vertices: Array) -> PolygonClosest:
    """Closest boundary point of a convex polygon (2-D) or vertical prism (3-D).

    Parameters
    ----------
    q : array (n,), n in {2, 3}
        Query point (robot centre), m.
    position : array (n,) or (2,)
        The polygon's reference point; ``vertices`` are relative to it (only x, y used).
    vertices : array (v, 2)
        Convex polygon, either winding (check with ``is_convex`` where data enters).

    Returns
    -------
    PolygonClosest
        The nearest point on the boundary (edges), the signed distance (negative when
        ``q`` is strictly inside) and the inside flag.
    """
    q = as_vector(q, "q")
    if q.shape[0] not in (2, 3):
        raise ValueError(f"q must be 2-D or 3-D, got shape {q.shape}")
    pos = as_vector(position, "position")
    if pos.shape[0] not in (2, q.shape[0]):
        raise ValueError(f"position must have shape (2,) or {q.shape}, got {pos.shape}")
    return closest_point_polygon_unchecked(q, pos, _as_polygon(vertices))


def closest_point_polygon_unchecked(q: Array, pos: Array, vertices: Array) -> PolygonClosest:
    """:func:`closest_point_polygon` for trusted inputs (finite q (2,)|(3,), pos, (v, 2))."""
    verts = vertices + pos[:2]
    start, edge = _edges(verts)
    rel = q[:2] - start                                     # (v, 2)
    len2 = np.einsum("ij,ij->i", edge, edge)
    t = np.clip(np.einsum("ij,ij->i", rel, edge) / np.where(len2 > 0.0, len2, 1.0), 0.0, 1.0)
    foot = start + t[:, None] * edge                       # nearest point on each edge
    dist = np.linalg.norm(q[:2] - foot, axis=1)
    best = int(np.argmin(dist))
    # Strictly inside a convex polygon: strictly on the interior side of every edge.
    cross = edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]
    orient = math.copysign(1.0, _signed_area(verts))
    inside = bool(np.all(orient * cross > 0.0))
    point = q.copy()
    point[:2] = foot[best]
    d = float(dist[best])
    return PolygonClosest(point=point, signed_dist_m=-d if inside else d, inside=inside)


def polygon_surface_distance(q: Array, position: Array, vertices: Array, r_rob: float) -> float:
    """Gap between a robot disc/sphere of radius ``r_rob`` at ``q`` and a polygon/prism, m.

    Negative when they overlap (including ``q`` inside the polygon).
    """
    return closest_point_polygon(q, position, vertices).signed_dist_m - as_radius(r_rob, "r_rob")


def is_convex(vertices: object) -> bool:
    """True when ``vertices`` (v, 2) form a convex polygon (either winding).

    Requires at least 3 finite vertices, a non-zero area, no repeated consecutive
    vertices, all turns the same way (collinear vertices allowed) and one full turn in
    total (so a self-intersecting star is rejected).
    """
    try:
        verts = _as_polygon(vertices)
    except ValueError:
        return False
    _, edge = _edges(verts)
    if np.any(np.einsum("ij,ij->i", edge, edge) == 0.0) or _signed_area(verts) == 0.0:
        return False
    nxt = np.roll(edge, -1, axis=0)
    cross = edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]
    dot = np.einsum("ij,ij->i", edge, nxt)
    tol = 1e-12 * float(np.max(np.einsum("ij,ij->i", edge, edge)))
    if np.any(cross > tol) and np.any(cross < -tol):
        return False
    turning = float(np.sum(np.arctan2(cross, dot)))
    return abs(abs(turning) - 2.0 * math.pi) < 1e-6
