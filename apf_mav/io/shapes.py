"""Polygon validation for track shapes: strictly convex, simple, non-degenerate.

:func:`polygon_problem` returns the reason a vertex list is not a usable obstacle
polygon, or ``None``. It is written as the one place the codec asks, so that it can be
replaced by ``apf_mav.core.geometry.validate_polygon`` (the safety work's single polygon
check) once that exists, without touching the codec: wrap it to return ``str(error)``.

Refused: fewer than 3 vertices; non-finite or out-of-range coordinates; repeated
vertices (an edge shorter than :data:`MIN_EDGE_M`); three consecutive vertices on one
line (a collinear vertex, to within a turn of :data:`COLLINEAR_SIN`); turns in both
directions (concave); turns adding up to more than one revolution (self-intersecting,
e.g. a pentagram). Pure Python: for at most a few dozen vertices it is faster than numpy,
and with coordinates bounded by ``MAX_ABS_VERTEX_M`` nothing overflows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from apf_mav.estimation.bounds import MAX_ABS_VERTEX_M
from apf_mav.estimation.types import FloatArray

MIN_EDGE_M = 1e-6      # shorter edges count as a repeated vertex
COLLINEAR_SIN = 1e-9   # |sin(turn)| at or below this is a straight vertex


def polygon_problem(vertices: FloatArray | Sequence[Sequence[float]]) -> str | None:
    """Why ``vertices`` (v, 2) is not a strictly convex simple polygon, or None. Never raises
    for a sequence of number pairs."""
    try:
        pts = [(float(v[0]), float(v[1])) for v in vertices]
    except (TypeError, ValueError, IndexError, OverflowError):
        return "vertices must be [x, y] number pairs"
    n = len(pts)
    if n < 3:
        return f"a polygon needs at least 3 vertices, got {n}"
    for i, (x, y) in enumerate(pts):
        if not (math.isfinite(x) and math.isfinite(y)):
            return f"vertex {i} is not finite"
        if abs(x) > MAX_ABS_VERTEX_M or abs(y) > MAX_ABS_VERTEX_M:
            return f"vertex {i} is more than {MAX_ABS_VERTEX_M:g} m from the position"
    edges = [(pts[(i + 1) % n][0] - pts[i][0], pts[(i + 1) % n][1] - pts[i][1])
             for i in range(n)]
    lengths = [math.hypot(ex, ey) for ex, ey in edges]
    for i, length in enumerate(lengths):
        if length < MIN_EDGE_M:
            return f"vertices {i} and {(i + 1) % n} are repeated"
    sign, turning = 0, 0.0
    for i in range(n):
        (ax, ay), (bx, by) = edges[i], edges[(i + 1) % n]
        cross = ax * by - ay * bx
        vertex = (i + 1) % n
        if abs(cross) <= COLLINEAR_SIN * lengths[i] * lengths[(i + 1) % n]:
            return f"vertex {vertex} is collinear with its neighbours"
        s = 1 if cross > 0.0 else -1
        if sign and s != sign:
            return f"polygon is not convex (it turns the other way at vertex {vertex})"
        sign = s
        turning += math.atan2(cross, ax * bx + ay * by)
    if abs(abs(turning) - 2.0 * math.pi) > 1e-6:
        windings = round(abs(turning) / (2.0 * math.pi))
        return f"polygon is self-intersecting (its boundary winds {windings} times)"
    return None


def is_convex(vertices: FloatArray | Sequence[Sequence[float]]) -> bool:
    """True when :func:`polygon_problem` finds nothing wrong."""
    return polygon_problem(vertices) is None
