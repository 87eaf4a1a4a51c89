"""Closest boundary points, outward normals and surface distances: spheres, convex polygons.

Pure numpy; 2-D and 3-D. In 3-D a polygon is a vertical prism of infinite height (its
cross-section in the x-y plane is the polygon), so its closest point has the query's z.
The robot is a disc/sphere of radius ``R_rob``; the surface distance is the gap between
its surface and the obstacle's (negative when they overlap). These feed eq. (19)'s
``q_obs`` (closest boundary point) and ``rho_obs - R_rob``, and the safety filter's
barrier rows (:mod:`apf_mav.core.safety`), which need the outward normal: the gradient of
the signed distance with respect to the query point (unit length; for a convex shape
the signed distance is convex, so ``d(q + e) >= d(q) + n . e`` for every displacement).

Polygon vertex lists enter through :func:`validate_polygon` (convex, simple, no repeated
or collinear vertices); the functions here assume that.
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
    normal : array (n,)
        Outward unit normal: the gradient of the signed distance at the query (from the
        boundary point toward the query outside, from the query toward the boundary
        point inside; on the boundary, the edge's outward normal). Horizontal in 3-D.
    """

    point: Array
    signed_dist_m: float
    inside: bool
    normal: Array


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
    normal = np.zeros_like(q)
    normal[:2] = _normal_2d(q[:2] - foot[best], d, edge[best], orient, inside)
    return PolygonClosest(point=point, signed_dist_m=-d if inside else d, inside=inside,
                          normal=normal)


def _normal_2d(rel: Array, dist: float, edge: Array, orient: float, inside: bool) -> Array:
    """Outward unit normal from the query-minus-foot vector, or the edge's on the boundary."""
    if dist > 0.0:
        return (-rel if inside else rel) / dist
    out = orient * np.array([edge[1], -edge[0]])  # right of a CCW edge is outside
    return out / float(np.linalg.norm(out))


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


def validate_polygon(vertices: object) -> Array:
    """The vertex list as a float64 (v, 2) array, or ValueError saying what is wrong.

    Accepted: at least 3 finite ``[x, y]`` vertices forming a convex, simple polygon of
    either winding, with no repeated consecutive vertices and no vertex collinear with
    its two neighbours (a degenerate corner: remove it). Refused, with the vertex named:
    non-convex (a reflex corner), self-intersecting (the edges wind round more than
    once), collinear (zero area, or a straight "corner"). Used where polygons enter:
    scenario files and track messages. Returns a copy; the vertex order is kept.
    """
    try:
        verts = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("polygon vertices must be a list of [x, y] pairs of numbers, got "
                         f"{vertices!r}") from None
    if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
        raise ValueError(f"polygon vertices must have shape (v, 2) with v >= 3, got "
                         f"{verts.shape}")
    if not np.all(np.isfinite(verts)):
        raise ValueError("polygon vertices must be finite")
    nv = verts.shape[0]
    _, edge = _edges(verts)
    length = np.sqrt(np.einsum("ij,ij->i", edge, edge))
    for k in np.flatnonzero(length == 0.0):
        raise ValueError(f"polygon vertices {k} and {(k + 1) % nv} are the same point "
                         f"{verts[k].tolist()}")
    nxt = np.roll(edge, -1, axis=0)
    cross = edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]  # turn at vertex k + 1
    straight = np.abs(cross) <= 1e-9 * length * np.roll(length, -1)
    if np.all(straight):
        raise ValueError("polygon vertices are all collinear (zero area)")
    for k in np.flatnonzero(straight):
        raise ValueError(f"polygon vertex {(k + 1) % nv} {verts[(k + 1) % nv].tolist()} is "
                         "collinear with its neighbours (a degenerate corner; remove it)")
    sign = np.sign(cross)
    if np.any(sign != sign[0]):
        bad = int(np.flatnonzero(sign != np.sign(np.sum(sign)))[0])
        raise ValueError(f"polygon is not convex: vertex {(bad + 1) % nv} "
                         f"{verts[(bad + 1) % nv].tolist()} turns the other way")
    turning = float(np.sum(np.arctan2(cross, np.einsum("ij,ij->i", edge, nxt))))
    if abs(abs(turning) - 2.0 * math.pi) > 1e-6:
        raise ValueError(f"polygon is self-intersecting: its edges wind "
                         f"{abs(turning) / (2.0 * math.pi):.0f} times round")
    return verts


@dataclass(frozen=True, slots=True)
class Boundary:
    """Each obstacle's nearest boundary point to a query, vectorised over m obstacles.

    Attributes
    ----------
    points : array (m, n)
        Closest boundary points, m.
    normals : array (m, n)
        Outward unit normals (gradient of the signed distance at the query point).
    clearance_m : array (m,)
        Signed surface-to-surface gap to a robot of radius ``r_rob``, m (negative when
        overlapping).
    inside : array (m,) of bool
        True where the query point is strictly inside the obstacle.
    """

    points: Array
    normals: Array
    clearance_m: Array
    inside: NDArray[np.bool_]


def obstacle_boundary(q: Array, pos: Array, radius_m: Array,
                      polygons: tuple[Array | None, ...] | None, r_rob: float) -> Boundary:
    """Closest points, outward normals and clearances of spheres and polygons/prisms.

    Parameters
    ----------
    q : array (n,)
        Query point (robot centre), m; n in {2, 3}.
    pos : array (m, n)
        Reference points: sphere centres, polygon origins.
    radius_m : array (m,)
        Sphere radii (ignored where a polygon is given).
    polygons : None or tuple of m entries, each None (sphere) or (v, 2) convex vertices
        relative to ``pos`` (a vertical prism in 3-D). Validated by :func:`validate_polygon`
        where they entered.
    r_rob : float
        Robot radius, m.

    Notes
    -----
    Vectorised: the spheres in one pass, all polygons' edges concatenated in another
    (the same answers as :func:`closest_point_sphere` / :func:`closest_point_polygon`,
    including their tie-breaking). At a sphere's centre the normal is +x.
    """
    q = as_vector(q, "q")
    n = q.shape[0]
    c = as_rows(pos, "pos", n)
    r = np.asarray(radius_m, dtype=np.float64).reshape(-1)
    if r.shape[0] != c.shape[0] or not np.all(np.isfinite(r)) or np.any(r < 0.0):
        raise ValueError(f"radius_m must be {c.shape[0]} finite values >= 0, got {radius_m!r}")
    r_rob = as_radius(r_rob, "r_rob")
    checked: tuple[Array | None, ...] | None = None
    if polygons is not None:
        if len(polygons) != c.shape[0]:
            raise ValueError(f"polygons must have {c.shape[0]} entries, got {len(polygons)}")
        if n not in (2, 3) and any(p is not None for p in polygons):
            raise ValueError(f"q must be 2-D or 3-D for polygons, got shape {q.shape}")
        checked = tuple(None if p is None else _as_polygon(p) for p in polygons)
    return obstacle_boundary_unchecked(q, c, r, checked, r_rob)


def obstacle_boundary_unchecked(q: Array, pos: Array, radius_m: Array,
                                polygons: tuple[Array | None, ...] | None,
                                r_rob: float) -> Boundary:
    """:func:`obstacle_boundary` for trusted inputs (float64, finite, the shapes above)."""
    d = relative(q[None, :], pos)
    dist = norm_rows(d)
    normals = unit_rows(d, dist)
    normals[dist == 0.0, 0] = 1.0
    points = pos + radius_m[:, None] * normals
    clearance = dist - radius_m - r_rob
    inside = dist < radius_m
    idx = [] if polygons is None else [k for k, p in enumerate(polygons) if p is not None]
    if idx and polygons is not None:
        sel = np.asarray(idx)
        pts2, nrm2, sd, ins = _polygons_closest(q[:2], pos[sel, :2],
                                                [np.asarray(polygons[k]) for k in idx])
        points[sel, :2] = pts2
        points[sel, 2:] = q[2:]
        normals[sel] = 0.0
        normals[sel, :2] = nrm2
        clearance[sel] = sd - r_rob
        inside[sel] = ins
    return Boundary(points=points, normals=normals, clearance_m=clearance, inside=inside)


def _polygons_closest(q2: Array, origins: Array, polys: list[Array]
                      ) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
    """Closest points (k, 2), normals (k, 2), signed distances (k,) and inside (k,) of k
    polygons at once, all edges concatenated (owner = polygon index)."""
    counts = np.array([p.shape[0] for p in polys])
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    start = np.concatenate([p + o for p, o in zip(polys, origins, strict=True)])
    edge = np.concatenate([np.roll(p, -1, axis=0) - p for p in polys])
    owner = np.repeat(np.arange(len(polys)), counts)
    rel = q2 - start
    len2 = np.einsum("ij,ij->i", edge, edge)
    t = np.clip(np.einsum("ij,ij->i", rel, edge) / np.where(len2 > 0.0, len2, 1.0), 0.0, 1.0)
    foot = start + t[:, None] * edge
    dist = np.linalg.norm(q2 - foot, axis=1)
    best = np.lexsort((dist, owner))[offsets]          # first nearest edge of each polygon
    area2 = np.add.reduceat(start[:, 0] * edge[:, 1] - edge[:, 0] * start[:, 1], offsets)
    orient = np.where(area2 >= 0.0, 1.0, -1.0)
    cross = edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]
    inside = np.logical_and.reduceat(orient[owner] * cross > 0.0, offsets)
    d = dist[best]
    diff = q2 - foot[best]
    e = edge[best]
    out = orient[:, None] * np.stack([e[:, 1], -e[:, 0]], axis=1)
    out = out / np.linalg.norm(out, axis=1, keepdims=True)
    safe = np.where(d > 0.0, d, 1.0)[:, None]
    normal = np.where((d > 0.0)[:, None], np.where(inside[:, None], -diff, diff) / safe, out)
    return foot[best], normal, np.where(inside, -d, d), inside


def segment_polygon_distance(a: Array, b: Array, position: Array, vertices: Array) -> float:
    """Distance (x-y) from the segment ``a``-``b`` to a convex polygon; 0 when they meet.

    ``a``, ``b`` (n,) and ``position`` (2,) or (n,): only x, y are used (a prism in 3-D);
    ``vertices`` (v, 2) relative to ``position``.
    """
    p, r = np.asarray(a, dtype=np.float64)[:2], np.asarray(b, dtype=np.float64)[:2]
    verts = _as_polygon(vertices) + np.asarray(position, dtype=np.float64)[:2]
    start, edge = _edges(verts)
    if closest_point_polygon(p, np.zeros(2), verts).inside:
        return 0.0
    seg = r - p

    def cross(u: Array, w: Array) -> Array:
        return np.asarray(u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0])

    o1, o2 = cross(seg, start - p), cross(seg, start + edge - p)
    o3, o4 = cross(edge, p - start), cross(edge, r - start)
    proper = (o1 * o2 <= 0.0) & (o3 * o4 <= 0.0) & ~((o1 == 0) & (o2 == 0))
    if np.any(proper):
        return 0.0
    ends = min(abs(closest_point_polygon(x, np.zeros(2), verts).signed_dist_m) for x in (p, r))
    denom = float(seg @ seg)
    s = np.clip((verts - p) @ seg / denom, 0.0, 1.0) if denom > 0.0 else np.zeros(len(verts))
    corners = float(np.min(np.linalg.norm(verts - (p + s[:, None] * seg), axis=1)))
    return min(ends, corners)
