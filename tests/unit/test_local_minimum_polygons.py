"""The section 2.4 monitor treats polygons as polygons: blocking and wall following."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.geometry import closest_point_polygon, obstacle_boundary
from apf_mav.core.local_minimum import (
    ESCAPE,
    FIELD,
    WAITING,
    LocalMinimumMonitor,
    ObstacleView,
    wall_carrot,
)
from apf_mav.core.params import LocalMinimumConfig
from apf_mav.core.types import TargetState

pytestmark = pytest.mark.unit

R_ROB = 0.5
CFG = LocalMinimumConfig(window_s=2.0, progress_m=0.5, wait_s=1.0, standoff_m=1.0,
                         goal_radius_m=1.0, escape_timeout_s=10.0)
GOAL = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
# a wall 10 m long (north-south), 0.4 m thick, its origin at its middle
WALL = np.array([[-0.2, -5.0], [0.2, -5.0], [0.2, 5.0], [-0.2, 5.0]])
SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def view(origin: tuple[float, float], verts: np.ndarray, q: np.ndarray) -> ObstacleView:
    pos = np.array([origin])
    b = obstacle_boundary(q, pos, np.zeros(1), (verts,), R_ROB)
    bound = np.array([float(np.max(np.linalg.norm(verts, axis=1)))])
    return ObstacleView(pos, np.zeros((1, 2)), np.zeros((1, 2)), bound, b.clearance_m,
                        (verts,))


def modes_at(q: np.ndarray, origin: tuple[float, float], verts: np.ndarray,
             seconds: float = 4.0) -> tuple[list[str], LocalMinimumMonitor]:
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    modes = [mon.update(0.1 * n, q, GOAL, view(origin, verts, q)).mode
             for n in range(round(seconds / 0.1))]
    return modes, mon


def test_a_wall_beside_the_line_is_not_a_trap_though_its_circle_would_be() -> None:
    # The wall at x = 5 spans y in [1.5, 11.5]: the line y = 0 passes 1.5 m below its end.
    # Its enclosing circle (radius ~5 m about (5, 6.5)) covers the line; the polygon not.
    q = np.array([3.0, 0.0])
    modes, _ = modes_at(q, (5.0, 6.5), WALL)
    assert set(modes) == {FIELD}


def test_a_wall_across_the_line_traps_then_the_carrot_follows_it() -> None:
    q = np.array([3.0, 1.0])                  # stuck in front of the wall at x = 5
    modes, mon = modes_at(q, (5.0, 0.0), WALL)
    assert WAITING in modes and modes[-1] == ESCAPE
    carrot = mon.update(4.0, q, GOAL, view((5.0, 0.0), WALL, q)).target.pos_m
    # on the wall grown by R_rob + standoff, walked along its near face (x = 4.8 - 1.5)
    gap = closest_point_polygon(carrot, np.array([5.0, 0.0]), WALL).signed_dist_m
    assert gap == pytest.approx(R_ROB + CFG.standoff_m, abs=1e-9)
    assert abs(carrot[1] - q[1]) > 1.0 and carrot[0] < 5.0   # moved along the near face


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_wall_carrot_is_on_the_grown_boundary_and_walks_by_the_lead(side: float) -> None:
    rng = np.random.default_rng(0)
    grow = 1.5
    lead = math.pi / 4 * (grow + math.sqrt(4.0 / math.pi))   # square: area 4
    for _ in range(200):
        q = rng.uniform(-4.0, 4.0, 2)
        c = wall_carrot(q, np.zeros(2), SQUARE, grow, side)
        res = closest_point_polygon(c, np.zeros(2), SQUARE)
        assert res.signed_dist_m == pytest.approx(grow, abs=1e-9)
        # the walk's direction: counter-clockwise about the centre for +1
        start = closest_point_polygon(q, np.zeros(2), SQUARE)
        p0 = start.point + grow * start.normal
        cross = p0[0] * c[1] - p0[1] * c[0]
        assert np.sign(cross) == side
        # the chord is at most the arc length walked, and not much shorter on a square
        assert np.linalg.norm(c - p0) <= lead + 1e-9
        assert np.linalg.norm(c - p0) >= 0.6 * lead


def test_wall_carrot_matches_the_circle_rule_on_a_round_polygon() -> None:
    r, grow = 2.0, 1.5
    ang = np.arange(720) * (2 * math.pi / 720)
    disc = r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    q = np.array([-6.0, 0.5])
    bearing = math.atan2(q[1], q[0])
    want = (r + grow) * np.array([math.cos(bearing + math.pi / 4),
                                  math.sin(bearing + math.pi / 4)])
    np.testing.assert_allclose(wall_carrot(q, np.zeros(2), disc, grow, 1.0), want, atol=2e-3)
    # clockwise, and the polygon given the other way round: the same answer
    want_cw = (r + grow) * np.array([math.cos(bearing - math.pi / 4),
                                     math.sin(bearing - math.pi / 4)])
    np.testing.assert_allclose(wall_carrot(q, np.zeros(2), disc[::-1], grow, -1.0), want_cw,
                               atol=2e-3)
