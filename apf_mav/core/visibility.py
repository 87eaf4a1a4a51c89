"""A planar obstacle map of convex polygons, segment tests, and a bounded visibility-graph
A* over it (the search behind :mod:`apf_mav.core.subgoal`).

Every obstacle becomes a convex polygon in the x-y plane, grown by an inflation ``r``
(the robot's radius plus a clearance), written as half-planes ``n_k . x <= c_k``:

- a sphere (circle) of radius ``rho`` about ``p``: the regular ``K``-gon circumscribing
  the disc of radius ``rho + r`` (``n_k`` at angles ``2 pi k / K``, ``c_k = n_k . p +
  rho + r``); in 3-D its cross-section at the robot's height ``z``, radius
  ``sqrt((rho + r)^2 - (z - p_z)^2)`` (no polygon when the sphere does not reach ``z``);
- a convex polygon (prism): its edges' half-planes moved out by ``r``, and at each corner
  whose outward normal turns by ``theta`` the ``ceil(theta / (pi / 4)) - 1`` tangent
  lines of the rounded corner between them: the polygon circumscribes the grown shape
  (the Minkowski sum with the disc of radius ``r``), its corners at most
  ``r / cos(pi / 8) - r`` (8 %) outside it.

The grown polygons contain the configuration-space obstacles, so a path outside them
keeps at least the clearance from every surface. The nodes of the visibility graph
(Lozano-Perez & Wesley 1979, "An algorithm for planning collision-free paths among
polyhedral obstacles", CACM 22(10)) are the start, the goal and the grown polygons'
vertices outside every other grown polygon; two nodes are joined when the segment between
them does not enter any polygon's interior (boundaries are free). The shortest path among
polygons is a chain of such segments with polygon vertices as its corners, so A* over this
graph (Euclidean heuristic, admissible and consistent) returns it. Edges are evaluated
lazily, one expansion at a time, vectorised over the candidate nodes; the search stops
after ``max_expansions`` expansions.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Interior test margin (m): points this close to a polygon's boundary count as outside.
EPS_M = 1e-7
#: The offset of padding half-planes (no constraint) and of empty polygons.
_FAR = 1e18
CORNER_STEP_RAD = math.pi / 4.0


@dataclass(frozen=True, slots=True)
class PlanarMap:
    """Grown convex polygons as half-planes ``normals . x <= offsets``, two growths.

    ``normals`` (P, K, 2), padded with zero rows; ``soft`` (P, K): grown by the robot's
    radius and the clearance; ``hard`` (P, K): by the robot's radius alone (where the
    robot's centre would touch); padding rows hold ``_FAR``, an empty polygon ``-_FAR``.
    ``vertices``: the soft polygons' vertices, (V, 2); ``owner`` (V,): their polygon;
    ``source`` (P,): each polygon's obstacle index in the planner's input.
    """

    normals: Array
    soft: Array
    hard: Array
    vertices: Array
    owner: NDArray[np.int64]
    source: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.normals.shape[0])

    def subset(self, keep: NDArray[np.int64]) -> PlanarMap:
        """The map of polygons ``keep`` (indices into this map)."""
        pos = np.full(len(self), -1, dtype=np.int64)
        pos[keep] = np.arange(keep.size)
        sel = pos[self.owner] >= 0
        return PlanarMap(self.normals[keep], self.soft[keep], self.hard[keep],
                         self.vertices[sel], pos[self.owner[sel]], self.source[keep])


def _corner_normals(verts: Array) -> tuple[Array, Array]:
    """Outward normals (k, 2) of a convex polygon's edges with its corners' tangent
    normals between them, and the vertex (k, 2) each half-plane passes through."""
    area2 = float(np.sum(verts[:, 0] * np.roll(verts[:, 1], -1)
                         - np.roll(verts[:, 0], -1) * verts[:, 1]))
    if area2 < 0.0:
        verts = verts[::-1]
    edge = np.roll(verts, -1, axis=0) - verts
    ang = np.arctan2(-edge[:, 0], edge[:, 1])                  # outward normal of CCW edge
    normals, points = [], []
    for i in range(verts.shape[0]):
        normals.append(ang[i])
        points.append(verts[i])
        turn = (ang[(i + 1) % len(ang)] - ang[i]) % (2.0 * math.pi)
        steps = max(1, math.ceil(turn / CORNER_STEP_RAD - 1e-9))
        for j in range(1, steps):
            normals.append(ang[i] + turn * j / steps)
            points.append(verts[(i + 1) % len(verts)])
    a = np.asarray(normals)
    return np.stack([np.cos(a), np.sin(a)], axis=1), np.asarray(points)


def _vertices(normals: Array, offsets: Array) -> Array:
    """The vertices of ``n_k . x <= c_k`` (consecutive, non-parallel lines), (k, 2)."""
    n2, c2 = np.roll(normals, -1, axis=0), np.roll(offsets, -1)
    det = normals[:, 0] * n2[:, 1] - normals[:, 1] * n2[:, 0]
    x = (offsets * n2[:, 1] - c2 * normals[:, 1]) / det
    y = (normals[:, 0] * c2 - n2[:, 0] * offsets) / det
    return np.stack([x, y], axis=1)


def build_map(z: float | None, pos: Array, radius_m: Array,
              polygons: tuple[Array | None, ...] | None, select: NDArray[np.int64],
              r_soft: float, r_hard: float, circle_sides: int) -> PlanarMap:
    """The planar map of the obstacles ``select`` (indices into ``pos``, (m, n)).

    ``z``: the robot's height in 3-D (None in 2-D); ``radius_m`` (m,) sphere radii;
    ``polygons`` as :class:`apf_mav.core.types.Obstacles`; growths ``r_soft >= r_hard >= 0``.
    """
    rows: list[tuple[Array, Array, Array, int]] = []
    k = circle_sides
    ang = 2.0 * math.pi * np.arange(k) / k
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for idx in select.tolist():
        verts = None if polygons is None else polygons[idx]
        p2 = pos[idx, :2]
        if verts is not None:
            nrm, pts = _corner_normals(np.asarray(verts, dtype=np.float64) + p2)
            c0 = np.einsum("ij,ij->i", nrm, pts)
            rows.append((nrm, c0 + r_soft, c0 + r_hard, idx))
            continue
        dz = 0.0 if z is None else z - float(pos[idx, 2])
        rad = float(radius_m[idx])
        soft2, hard2 = (rad + r_soft) ** 2 - dz * dz, (rad + r_hard) ** 2 - dz * dz
        if soft2 <= 0.0:
            continue
        c0 = ring @ p2
        hard = c0 + math.sqrt(hard2) if hard2 > 0.0 else np.full(k, -_FAR)
        rows.append((ring, c0 + math.sqrt(soft2), hard, idx))
    width = max((r[0].shape[0] for r in rows), default=1)
    p = len(rows)
    normals, soft = np.zeros((p, width, 2)), np.full((p, width), _FAR)
    hard = np.full((p, width), _FAR)
    verts, owner = [], []
    for i, (nrm, cs, ch, _) in enumerate(rows):
        normals[i, :nrm.shape[0]], soft[i, :nrm.shape[0]], hard[i, :nrm.shape[0]] = nrm, cs, ch
        verts.append(_vertices(nrm, cs))
        owner.append(np.full(nrm.shape[0], i, dtype=np.int64))
    return PlanarMap(normals, soft, hard,
                     np.concatenate(verts) if verts else np.zeros((0, 2)),
                     np.concatenate(owner) if owner else np.zeros(0, np.int64),
                     np.asarray([r[3] for r in rows], dtype=np.int64))


def inside(points: Array, normals: Array, offsets: Array) -> NDArray[np.bool_]:
    """(V, P): point v strictly inside polygon p (beyond ``EPS_M``)."""
    if normals.shape[0] == 0:
        return np.zeros((points.shape[0], 0), bool)
    return np.all(np.einsum("vd,pkd->vpk", points, normals) < offsets[None] - EPS_M, axis=2)


def blocked_by(a: Array, b: Array, normals: Array, offsets: Array) -> NDArray[np.bool_]:
    """(S, P): segment ``a[s] -> b[s]`` enters polygon p's interior (``offsets`` (P, K),
    or (S, P, K) per segment). The parametric interval of the segment inside every
    half-plane (Cyrus & Beck 1978) is not empty."""
    if normals.shape[0] == 0 or a.shape[0] == 0:
        return np.zeros((a.shape[0], normals.shape[0]), bool)
    na = np.einsum("sd,pkd->spk", a, normals)
    nd = np.einsum("sd,pkd->spk", b - a, normals)
    num = (offsets if offsets.ndim == 3 else offsets[None]) - EPS_M - na
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / nd
    lo = np.max(np.where(nd < 0.0, ratio, -np.inf), axis=2, initial=-np.inf)
    hi = np.min(np.where(nd > 0.0, ratio, np.inf), axis=2, initial=np.inf)
    never = np.any((nd == 0.0) & (num <= 0.0), axis=2)
    return (np.maximum(lo, 0.0) < np.minimum(hi, 1.0) - 1e-12) & ~never


def offsets_from(point: Array, world: PlanarMap) -> Array:
    """Soft offsets with the polygons that hold ``point`` relaxed to their hard growth (a
    robot within the clearance of an obstacle may still leave it), (P, K)."""
    holds = inside(point[None], world.normals, world.soft)[0]
    return np.where(holds[:, None], world.hard, world.soft)


@dataclass(frozen=True, slots=True)
class SearchResult:
    """A* over one map: the path's corners (start excluded, goal last), whether a path
    was found, and the number of expansions."""

    corners: Array
    found: bool
    expansions: int


def shortest_path(start: Array, goal: Array, world: PlanarMap,
                  max_expansions: int) -> SearchResult:
    """A* on the visibility graph of ``world`` from ``start`` to ``goal`` (2,)."""
    keep = ~np.any(inside(world.vertices, world.normals, world.soft), axis=1)
    nodes = np.vstack([start[None], goal[None], world.vertices[keep]])
    n = nodes.shape[0]
    off_start, off_goal = offsets_from(start, world), offsets_from(goal, world)
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, bool)
    g[0] = 0.0
    heap = [(float(np.linalg.norm(goal - start)), 0)]
    expansions = 0
    while heap and expansions < max_expansions:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        if u == 1:
            break
        closed[u] = True
        expansions += 1
        cand = np.flatnonzero(~closed)
        ends = nodes[cand]
        free = ~np.any(blocked_by(np.broadcast_to(nodes[u], ends.shape), ends, world.normals,
                                  off_start if u == 0 else world.soft), axis=1)
        to_goal = cand == 1
        if np.any(to_goal):            # relaxed at the goal too (and at the start)
            off = np.minimum(off_start, off_goal) if u == 0 else off_goal
            free[to_goal] = not np.any(blocked_by(nodes[u][None], goal[None],
                                                  world.normals, off))
        for v, step in zip(cand[free].tolist(),
                           np.linalg.norm(ends[free] - nodes[u], axis=1).tolist(), strict=True):
            if g[u] + step < g[v]:
                g[v], parent[v] = g[u] + step, u
                heapq.heappush(heap, (g[v] + float(np.linalg.norm(goal - nodes[v])), v))
    if not math.isfinite(g[1]):
        return SearchResult(np.zeros((0, 2)), False, expansions)
    chain, u = [], 1
    while u > 0:
        chain.append(nodes[u])
        u = int(parent[u])
    return SearchResult(np.asarray(chain[::-1]), True, expansions)
