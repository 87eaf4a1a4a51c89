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
lazily, one expansion at a time, vectorised over the candidate nodes (the open set is a
dense array: the graph has at most a few hundred nodes); the search stops after
``max_expansions`` expansions.
"""

from __future__ import annotations

import functools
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
    ``source`` (P,): each polygon's obstacle index in the planner's input; ``centre``
    (P, 2) and ``reach`` (P,): a disc holding each soft polygon (the segment tests'
    prefilter).
    """

    normals: Array
    soft: Array
    hard: Array
    vertices: Array
    owner: NDArray[np.int64]
    source: NDArray[np.int64]
    centre: Array
    reach: Array

    def __len__(self) -> int:
        return int(self.normals.shape[0])


@functools.lru_cache(maxsize=512)
def _corner_rows(key: bytes, count: int) -> tuple[Array, Array]:
    """Outward normals (k, 2) of a convex polygon's edges (vertices ``key``: ``count``
    float64 (x, y) pairs relative to its origin) with its corners' tangent normals between
    them, and each half-plane's offset ``n . vertex`` (k,) relative to the origin. Cached:
    an obstacle's shape is the same array tick after tick."""
    verts = np.frombuffer(key, dtype=np.float64).reshape(count, 2)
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
    nrm = np.stack([np.cos(a), np.sin(a)], axis=1)
    nrm.setflags(write=False)
    c0 = np.einsum("ij,ij->i", nrm, np.asarray(points))
    c0.setflags(write=False)
    return nrm, c0


def _vertices(normals: Array, offsets: Array, count: NDArray[np.int64]) -> Array:
    """(P, W, 2): vertex j of polygon p, where half-planes j and j + 1 (mod its
    ``count``) meet; rows past ``count`` are garbage (masked by the caller)."""
    width = normals.shape[1]
    j = np.arange(width)[None, :]
    nxt = np.where(j + 1 < count[:, None], j + 1, 0)
    rows = np.arange(normals.shape[0])[:, None]
    n2, c2 = normals[rows, nxt], offsets[rows, nxt]
    det = normals[..., 0] * n2[..., 1] - normals[..., 1] * n2[..., 0]
    det = np.where(np.abs(det) > 1e-12, det, 1.0)
    x = (offsets * n2[..., 1] - c2 * normals[..., 1]) / det
    y = (normals[..., 0] * c2 - n2[..., 0] * offsets) / det
    return np.stack([x, y], axis=-1)


def build_map(z: float | None, pos: Array, vel: Array, radius_m: Array,
              polygons: tuple[Array | None, ...] | None, select: NDArray[np.int64],
              r_soft: float | Array, r_hard: float, circle_sides: int,
              sweep_s: float = 0.0) -> PlanarMap:
    """The planar map of the obstacles ``select`` (indices into ``pos``, (m, n)).

    ``z``: the robot's height in 3-D (None in 2-D); ``vel`` (m, n) the obstacles'
    velocities: with ``sweep_s > 0`` each soft polygon also covers the shape moved by
    ``vel sweep_s`` (the region it sweeps in the next ``sweep_s`` seconds at constant
    velocity: each half-plane's offset is the larger of the two positions'); ``radius_m``
    (m,) sphere radii; ``polygons`` as :class:`apf_mav.core.types.Obstacles`; growths
    ``r_soft >= r_hard >= 0`` (``r_soft`` one value, or one per entry of ``select``).
    Vectorised over the circles; the polygons' half-planes come
    from a cache keyed by their vertices.
    """
    is_poly = np.zeros(select.size, bool)
    if polygons is not None:
        is_poly = np.array([polygons[i] is not None for i in select.tolist()], dtype=bool)
    soft_r = np.broadcast_to(np.asarray(r_soft, dtype=np.float64), select.shape)
    circ, poly = select[~is_poly], select[is_poly]
    soft_c, soft_p = soft_r[~is_poly], soft_r[is_poly]
    # circles: the regular K-gon of each cross-section
    k = circle_sides
    ang = 2.0 * math.pi * np.arange(k) / k
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    dz = np.zeros(circ.size) if z is None else z - pos[circ, 2]
    soft2 = (radius_m[circ] + soft_c) ** 2 - dz * dz
    keep = soft2 > 0.0
    circ, soft2, dz = circ[keep], soft2[keep], dz[keep]
    hard2 = (radius_m[circ] + r_hard) ** 2 - dz * dz
    shapes = [_corner_rows(np.ascontiguousarray(polygons[i], dtype=np.float64).tobytes(),
                           int(np.shape(polygons[i])[0]))
              for i in poly.tolist()] if polygons is not None else []
    width = max([k if circ.size else 1, *(nrm.shape[0] for nrm, _ in shapes)])
    nc, npoly = circ.size, len(shapes)
    p = nc + npoly
    normals = np.zeros((p, width, 2))
    c0 = np.full((p, width), _FAR)
    count = np.full(p, k, dtype=np.int64)
    if nc:
        normals[:nc, :k] = ring
        c0[:nc, :k] = pos[circ, :2] @ ring.T
    for i, (nrm, rel) in enumerate(shapes):
        row = nc + i
        normals[row, :nrm.shape[0]] = nrm
        c0[row, :nrm.shape[0]] = rel + nrm @ pos[poly[i], :2]
        count[row] = nrm.shape[0]
    valid = np.arange(width)[None, :] < count[:, None]
    grow_soft = np.concatenate([np.sqrt(soft2), soft_p])
    grow_hard = np.concatenate([np.sqrt(np.maximum(hard2, 0.0)), np.full(npoly, r_hard)])
    src = np.concatenate([circ, poly]).astype(np.int64)
    ahead = np.maximum(np.einsum("pkd,pd->pk", normals, vel[src, :2] * sweep_s), 0.0)
    soft = np.where(valid, c0 + ahead + grow_soft[:, None], _FAR)
    hard = np.where(valid, c0 + grow_hard[:, None], _FAR)
    if nc:
        hard[:nc] = np.where((hard2 > 0.0)[:, None], hard[:nc], -_FAR)
        hard[:nc, k:] = _FAR
    verts = _vertices(normals, soft, count)
    owner = np.broadcast_to(np.arange(p)[:, None], (p, width))
    centre = np.where(valid[..., None], verts, 0.0).sum(axis=1) / count[:, None]
    spread = np.linalg.norm(verts - centre[:, None], axis=2)
    reach = np.max(np.where(valid, spread, 0.0), axis=1, initial=0.0) + 1e-6
    return PlanarMap(normals, soft, hard, verts[valid], owner[valid].astype(np.int64), src,
                     centre, reach)


def inside(points: Array, normals: Array, offsets: Array) -> NDArray[np.bool_]:
    """(V, P): point v strictly inside polygon p (beyond ``EPS_M``)."""
    if normals.shape[0] == 0:
        return np.zeros((points.shape[0], 0), bool)
    return np.all(np.einsum("vd,pkd->vpk", points, normals) < offsets[None] - EPS_M, axis=2)


def blocked_by(a: Array, b: Array, normals: Array, offsets: Array) -> NDArray[np.bool_]:
    """(S, P): segment ``a[s] -> b[s]`` enters polygon p's interior (``offsets`` (P, K)).
    The parametric interval of the segment inside every half-plane (Cyrus & Beck 1978) is
    not empty. Every pair is tested: the reference for :func:`blocked`."""
    if normals.shape[0] == 0 or a.shape[0] == 0:
        return np.zeros((a.shape[0], normals.shape[0]), bool)
    na = np.einsum("sd,pkd->spk", a, normals)
    nd = np.einsum("sd,pkd->spk", b - a, normals)
    return _clipped(offsets[None] - EPS_M - na, nd)


def _clipped(num: Array, nd: Array) -> NDArray[np.bool_]:
    """The Cyrus-Beck test over the last axis (the half-planes): some ``t`` in [0, 1]
    has ``t nd < num`` for every half-plane (``num = c - EPS - n . a``, ``nd = n . (b -
    a)``). A half-plane parallel to the segment (``nd = 0``) is taken as ``nd = -0``: it
    puts the lower bound at ``-inf`` when the segment is inside it (``num > 0``, so also
    the padding rows) and at ``+inf`` when outside."""
    nd = np.where(nd == 0.0, -1e-300, nd)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        ratio = num / nd
    back = nd < 0.0
    lo = np.max(ratio, axis=-1, where=back, initial=0.0)
    hi = np.min(ratio, axis=-1, where=~back, initial=1.0)
    return lo < hi - 1e-12


def blocked(world: PlanarMap, a: Array, b: Array, offsets: Array | None = None
            ) -> NDArray[np.bool_]:
    """(S,): segment ``a[s] -> b[s]`` enters some polygon of ``world`` (soft offsets, or
    ``offsets`` (P, K)). Only the pairs whose segment passes within a polygon's ``reach``
    of its centre are clipped: the same answer as :func:`blocked_by`, far cheaper when
    most obstacles are far from most segments."""
    off = world.soft if offsets is None else offsets
    if len(world) == 0 or a.shape[0] == 0:
        return np.zeros(a.shape[0], bool)
    if a.shape[0] * len(world) <= 64:           # few pairs: clip them all
        return np.any(_clipped(off[None] - EPS_M - np.einsum("sd,pkd->spk", a, world.normals),
                               np.einsum("sd,pkd->spk", b - a, world.normals)), axis=1)
    d = b - a                                               # (S, 2)
    w = world.centre[None] - a[:, None]                     # (S, P, 2)
    dd = np.einsum("sd,sd->s", d, d)
    t = np.clip(np.einsum("spd,sd->sp", w, d) / np.where(dd > 0.0, dd, 1.0)[:, None], 0.0, 1.0)
    gap = w - t[:, :, None] * d[:, None]
    near = np.einsum("spd,spd->sp", gap, gap) < world.reach[None] ** 2
    si, pi = np.nonzero(near)
    out = np.zeros(a.shape[0], bool)
    if si.size == 0:
        return out
    nrm = world.normals[pi]                                 # (C, K, 2)
    na = np.einsum("cd,ckd->ck", a[si], nrm)
    nd = np.einsum("cd,ckd->ck", d[si], nrm)
    hit = _clipped(off[pi] - EPS_M - na, nd)
    out[si[hit]] = True
    return out


def offsets_from(point: Array, world: PlanarMap) -> Array:
    """Soft offsets with the polygons that hold ``point`` relaxed to their hard growth (a
    robot within the clearance of an obstacle may still leave it), (P, K)."""
    holds = inside(point[None], world.normals, world.soft)[0]
    return np.where(holds[:, None], world.hard, world.soft)


@dataclass(frozen=True, slots=True)
class SearchResult:
    """A* over one map: the path's corners after the start (the goal last when
    ``complete``; else the path to the expanded node nearest the goal, an anytime answer
    when the expansions ran out), whether a path was found (False when none exists),
    whether it reaches the goal, and the number of expansions."""

    corners: Array
    found: bool
    complete: bool
    expansions: int


class PathSearch:
    """A* on the visibility graph of ``world`` from ``start`` to ``goal`` (2,), resumable:
    :meth:`expand` runs at most a given number of expansions, so a search can be spread
    over several planner ticks. The start and the goal may lie inside soft polygons
    (their edges then see those polygons' hard growth)."""

    def __init__(self, start: Array, goal: Array, world: PlanarMap) -> None:
        self.world = world
        keep = ~np.any(inside(world.vertices, world.normals, world.soft), axis=1)
        self.nodes = nodes = np.vstack([start[None], goal[None], world.vertices[keep]])
        n = nodes.shape[0]
        self._off_start = offsets_from(start, world)
        self._off_goal = offsets_from(goal, world)
        # every node's projection on every half-plane normal, once: a segment u -> v then
        # costs (P, K) subtractions, n . a = proj[u], n . (b - a) = proj[v] - proj[u]
        self._proj = np.einsum("nd,pkd->npk", nodes, world.normals)
        self._h = np.linalg.norm(nodes - goal, axis=1)
        self._g = np.full(n, np.inf)
        self._g[0] = 0.0
        self._f = np.full(n, np.inf)      # g + h of the open nodes (inf: closed or unseen)
        self._f[0] = self._h[0]
        self._parent = np.full(n, -1, dtype=np.int64)
        self._closed = np.zeros(n, bool)
        self.expansions = 0
        self._nearest = 0
        self.done = False

    def expand(self, budget: int) -> bool:
        """Run at most ``budget`` expansions; True once the search is over (the goal
        reached, or the open set empty)."""
        world, nodes, proj, f, g = self.world, self.nodes, self._proj, self._f, self._g
        for _ in range(budget):
            if self.done:
                break
            u = int(np.argmin(f))
            if not math.isfinite(f[u]) or u == 1:
                self.done = True
                break
            self._closed[u] = True
            f[u] = np.inf
            self.expansions += 1
            if self._h[u] < self._h[self._nearest]:
                self._nearest = u
            cand = np.flatnonzero(~self._closed)
            free = np.ones(cand.size, bool)
            if len(world):
                # only the (segment, polygon) pairs within the polygon's reach are clipped
                d = nodes[cand] - nodes[u]
                w = world.centre - nodes[u]
                dw = d @ w.T                                        # (S, P)
                dd = np.einsum("sd,sd->s", d, d)[:, None]
                t = np.clip(dw / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
                gap2 = np.einsum("pd,pd->p", w, w)[None] - 2.0 * t * dw + t * t * dd
                si, pi = np.nonzero(gap2 < world.reach[None] ** 2)
                if si.size:
                    base = (self._off_start if u == 0 else world.soft) - EPS_M - proj[u]
                    num = base[pi]
                    at_goal = cand[si] == 1
                    if np.any(at_goal):    # relaxed at the goal too (and at the start)
                        relax = (np.minimum(self._off_start, self._off_goal) if u == 0
                                 else self._off_goal)
                        num[at_goal] = (relax - EPS_M - proj[u])[pi[at_goal]]
                    hit = _clipped(num, proj[cand[si], pi] - proj[u, pi])
                    free[si[hit]] = False
            vis = cand[free]
            new = g[u] + np.linalg.norm(nodes[vis] - nodes[u], axis=1)
            better = new < g[vis]
            vis, new = vis[better], new[better]
            g[vis], self._parent[vis], f[vis] = new, u, new + self._h[vis]
        return self.done

    def result(self) -> SearchResult:
        """The path so far: to the goal when reached; when the expansions ran out first,
        (anytime) to the expanded node nearest the goal; none when the search proved that
        no path exists (the open set ran empty)."""
        complete = math.isfinite(self._g[1])
        end = 1 if complete else self._nearest
        if end == 0 or (self.done and not complete):
            return SearchResult(np.zeros((0, 2)), False, False, self.expansions)
        chain, u = [], end
        while u > 0:
            chain.append(self.nodes[u])
            u = int(self._parent[u])
        return SearchResult(np.asarray(chain[::-1]), True, complete, self.expansions)


def shortest_path(start: Array, goal: Array, world: PlanarMap,
                  max_expansions: int) -> SearchResult:
    """:class:`PathSearch` run to its end or ``max_expansions`` expansions."""
    search = PathSearch(start, goal, world)
    search.expand(max_expansions)
    return search.result()
