"""Traps and walls: a subgoal from a small bounded search that the field then tracks.

The field alone has local minima wherever obstacles sit between the robot and the goal:
in front of a long wall, inside a cup (a non-convex trap built from convex polygons),
where the section 2.4 wait-and-detour (:mod:`apf_mav.core.local_minimum`, which circles
one obstacle) does not lead out. With ``[planner.subgoal] enabled = true`` the planner
replaces the attraction's target, while the straight line to the goal is blocked, by a
carrot on the shortest path among the obstacles; the field's own equations (attraction,
repulsion, the safety filter under them) then fly it.

Each tick (:meth:`SubgoalPlanner.update`):

1. every ``1 / rate_hz`` seconds, the map: the obstacles slower than
   ``max_obstacle_speed_m_s`` within ``window_m`` (surface distance), the nearest
   ``max_obstacles`` of them, as convex polygons in the x-y plane grown by the robot's
   radius plus ``clearance_m`` (moving ones, faster than 0.05 m/s, by
   ``moving_clearance_m`` only, so that passing obstacles do not close the map's
   corridors; with ``sweep_s > 0`` also over the region they sweep in that time)
   (:mod:`apf_mav.core.visibility`); then, if the segment to
   the goal enters a grown polygon, the shortest path on the visibility graph (A*, at most
   ``max_expansions`` expansions);
2. the search runs ``expansions_per_s`` expansions a second, ``ceil(expansions_per_s
   dt)`` a tick (a search is spread over ticks, on the ticks that do not rebuild the map;
   the path found last is flown meanwhile); the path is kept while its legs stay
   clear (searched again every ``1 / search_rate_hz``) and pulled tight with each map
   and each new path: a corner is dropped once the next one (or the goal) is in sight;
3. the carrot is the point ``lookahead_m`` along the path from the robot, or the nearest
   point back to the first corner that is in sight; its velocity and acceleration are
   zero. When no corner is left (the goal in sight), or no path exists in the map, the
   answer is None and the planner uses the goal and the section 2.4 monitor as before.

Termination
-----------
*Each tick is bounded.* Selection is O(M) in the obstacle count (``argpartition``); the
map has at most ``max_obstacles`` polygons of at most ``K = max(circle_sides, v + 3v)``
half-planes (``v`` a polygon's vertex count: each corner adds at most 3 tangents); a tick
either rebuilds the map or runs at most ``ceil(expansions_per_s dt)`` A* expansions (and
a search at most ``max_expansions``), each one vectorised test of at most
``N = 2 + max_obstacles K`` segments against the polygons. Nothing depends on M beyond the
selection; the compute table (``apf-mav bench``) measures a replanning tick.

*Static obstacles and a still goal: the mode ends.* With a static map, the path length
``L(q)`` from the robot to the goal (the shortest path outside the grown polygons, which
A* returns when one exists: Lozano-Perez & Wesley 1979) is a function of the robot's
position alone, and it has no local minimum except at the goal: moving a distance ``s``
toward the first corner lowers it by exactly ``s``. So the field's traps cannot hold the
robot in this mode unless the field fails to track the carrot (the repulsion of the
walls along the path opposing the attraction). That is what the stall counter measures:
if ``L`` has not fallen by ``progress_m`` within ``stall_s`` seconds, a stall is counted
and the map is grown by another ``clearance_m`` (the path moves away from the walls, whose
repulsion falls with the distance); after ``max_stalls + 1`` stalls the mode gives up,
for good (until the goal moves by more than ``lookahead_m`` from where it gave up, or the
planner is reset). Between stalls ``L`` falls by at least ``progress_m`` per ``stall_s``,
so each phase lasts at most ``stall_s (L_phase / progress_m + 1)``, and there are at most
``max_stalls + 1`` phases: the mode ends, with the goal in sight (corners exhausted: the
plain field and the section 2.4 monitor, which declares no trap while the line of sight is
clear) or given up (the section 2.4 monitor). It never cycles: ``L`` is a
Lyapunov-like function of the position alone.

*Moving obstacles.* Obstacles faster than ``max_obstacle_speed_m_s`` are left to the
field; slower ones enter the map at their current positions, replanned at ``rate_hz``.
``L`` then depends on time, and no termination holds in general (an adversary can keep
closing the way). What still holds: every tick is bounded as above; the stall counter
bounds the time spent in the mode without progress, ``(max_stalls + 1) stall_s``, before
it gives up; collisions are the safety filter's business (``docs/safety.md``), never this
module's. A moving goal moves the path's last point; the same stall bound applies.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.reach_config import SubgoalConfig
from apf_mav.core.types import Obstacles, TargetState
from apf_mav.core.visibility import (
    PathSearch,
    PlanarMap,
    blocked,
    build_map,
    offsets_from,
)

Array = NDArray[np.float64]
SUBGOAL = "subgoal"
#: Obstacles slower than this (m/s) count as still: grown by the full clearance.
STILL_M_S = 0.05


class SubgoalPlanner:
    """The stateful subgoal search of the module docstring.

    Parameters
    ----------
    config : SubgoalConfig
        The ``[planner.subgoal]`` settings.
    robot_radius_m : float
        R_rob, m.
    ndim : int
        2 or 3 (in 3-D the map is the cross-section at the robot's height).
    """

    def __init__(self, config: SubgoalConfig, robot_radius_m: float, ndim: int) -> None:
        self.config = config
        self.robot_radius_m = robot_radius_m
        self.ndim = ndim
        self.reset()

    def reset(self) -> None:
        self._map: PlanarMap | None = None
        self._corners = np.zeros((0, 2))
        self._complete = True
        self._t_map = self._t_search = -math.inf
        self._search: PathSearch | None = None
        self._due = False                     # a search wanted (started on a map-free tick)
        self._best = (math.inf, 0.0)          # (path length, since when)
        self._stalls = 0
        self.searches = 0
        self._gave_up_at: Array | None = None

    @property
    def stalls(self) -> int:
        """Stalls counted so far (see the module docstring)."""
        return self._stalls

    @property
    def gave_up(self) -> bool:
        return self._gave_up_at is not None

    def update(self, t: float, dt: float, q: Array, goal: TargetState, obstacles: Obstacles,
               clearance_m: Array) -> TargetState | None:
        """The carrot to track at time ``t`` (s) for the interval ``dt`` (s), or None to
        track the goal itself."""
        c = self.config
        g2, q2 = goal.pos_m[:2], q[:2]
        if self._gave_up_at is not None:
            if float(np.linalg.norm(g2 - self._gave_up_at)) <= c.lookahead_m:
                return None
            self._gave_up_at, self._stalls = None, 0
        # a tick does the map's work or the search's, never both (the cost of one tick)
        fresh = t - self._t_map >= 1.0 / c.rate_hz - 1e-9
        if fresh:
            self._t_map = t
            self._map = self._build(q, obstacles, clearance_m)
            self._replan(t, q2, g2)
        else:
            if self._due and self._search is None and self._map is not None:
                self._start(t, q2, g2, self._map)
            if self._search is not None:
                fresh = self._advance(max(1, math.ceil(c.expansions_per_s * dt - 1e-9)))
        world = self._map
        if world is None or self._corners.shape[0] == 0:
            return None
        off_q = offsets_from(q2, world)
        if fresh:                           # pulled tight with each map and each path
            self._pull_tight(q2, g2, world, off_q, offsets_from(g2, world))
        carrot = self._carrot(q2, g2, world, off_q) if self._corners.shape[0] else None
        if carrot is None:                  # out of sight, or a partial path's end
            self._due = self._search is None
            return None
        pos = goal.pos_m.copy()
        pos[:2] = carrot
        zero = np.zeros_like(pos)
        return TargetState(pos, zero, zero.copy())

    # -- internals -----------------------------------------------------------------------

    def _replan(self, t: float, q2: Array, g2: Array) -> None:
        """After a new map: nothing when the goal is in sight, keep a path still clear
        (searching again every ``1 / search_rate_hz``), else search; count stalls."""
        c, world = self.config, self._map
        if world is None or not blocked(world, q2[None], g2[None], np.minimum(
                offsets_from(q2, world), offsets_from(g2, world)))[0]:
            self._corners, self._complete, self._search = np.zeros((0, 2)), True, None
            self._best, self._due = (math.inf, t), False
            return
        if self._search is None and (
                self._corners.shape[0] == 0 or t - self._t_search >= 1.0 / c.search_rate_hz - 1e-9
                or not self._clear(q2, g2, world)):
            self._due = True                 # started on the next tick
        if self._corners.shape[0] == 0:
            return
        length = _length(q2, self._corners) + (
            0.0 if self._complete else float(np.linalg.norm(g2 - self._corners[-1])))
        best, since = self._best
        if length < best - c.progress_m or not math.isfinite(best):
            self._best = (length, t)
        elif t - since >= c.stall_s:
            self._stalls += 1
            self._best = (length, t)
            if self._stalls > c.max_stalls:
                self._gave_up_at = g2.copy()
                self._corners = np.zeros((0, 2))

    def _start(self, t: float, q2: Array, g2: Array, world: PlanarMap) -> None:
        """A new search from here (run a few expansions a tick by :meth:`_advance`)."""
        self._t_search, self._due = t, False
        self.searches += 1
        self._search = PathSearch(q2, g2, world)

    def _advance(self, budget: int) -> bool:
        """This tick's share of the search; its path once it is over (or out of
        expansions: the anytime path to the node nearest the goal). True when a new path
        was taken."""
        c, search = self.config, self._search
        if search is None:
            return False
        left = c.max_expansions - search.expansions
        if not search.expand(min(budget, left)) and left > budget:
            return False
        found = search.result()
        self._search = None
        self._complete = found.complete
        if not found.found:
            self._corners = np.zeros((0, 2))
        else:
            self._corners = found.corners[:-1] if found.complete else found.corners
        return True

    def _clear(self, q2: Array, g2: Array, world: PlanarMap) -> bool:
        """The kept path's legs are all still clear."""
        pts = np.vstack([q2[None], self._corners] + ([g2[None]] if self._complete else []))
        if pts.shape[0] < 2:
            return False
        first = blocked(world, pts[:1], pts[1:2], offsets_from(q2, world))[0]
        middle = np.any(blocked(world, pts[1:-1], pts[2:])) if pts.shape[0] > 2 else False
        return not (first or middle)

    def _build(self, q: Array, obs: Obstacles, clearance_m: Array) -> PlanarMap | None:
        c = self.config
        if len(obs) == 0:
            return None
        speed = np.linalg.norm(obs.vel_m_s, axis=1)
        idx = np.flatnonzero((speed <= c.max_obstacle_speed_m_s) & (clearance_m <= c.window_m))
        if idx.size == 0:
            return None
        if idx.size > c.max_obstacles:
            part = np.argpartition(clearance_m[idx], c.max_obstacles - 1)[:c.max_obstacles]
            idx = idx[part]
        # still obstacles grown by the clearance (more after each stall); moving ones by
        # moving_clearance_m only: they pass, and must not close the map's corridors
        still = speed[idx] <= STILL_M_S
        grow = self.robot_radius_m + np.where(still, c.clearance_m * (1 + self._stalls),
                                              c.moving_clearance_m)
        world = build_map(None if self.ndim == 2 else float(q[2]), obs.pos_m, obs.vel_m_s,
                          obs.radius_m, obs.polygons, idx.astype(np.int64), grow,
                          self.robot_radius_m, c.circle_sides, c.sweep_s)
        return world if len(world) else None

    def _pull_tight(self, q2: Array, g2: Array, world: PlanarMap, off_q: Array,
                    off_g: Array) -> None:
        """Drop leading corners while the one after (or the goal) is in sight: one
        vectorised test of the robot's segments to every later point of the path."""
        n = self._corners.shape[0]
        if n == 0:
            return
        after = np.vstack([self._corners[1:]] + ([g2[None]] if self._complete else []))
        if after.shape[0]:
            free = ~blocked(world, np.broadcast_to(q2, after.shape), after, off_q)
            if self._complete:                      # the last segment ends at the goal
                free[-1] = not blocked(world, q2[None], g2[None],
                                       np.minimum(off_q, off_g))[0]
            run = int(np.argmin(free)) if not np.all(free) else free.size
            self._corners = self._corners[run:]
        if (not self._complete and self._corners.shape[0] == 1
                and float(np.linalg.norm(self._corners[0] - q2)) < 0.5 * self.config.lookahead_m):
            self._corners = np.zeros((0, 2))            # a partial path's end: search on

    def _carrot(self, q2: Array, g2: Array, world: PlanarMap, off_q: Array) -> Array | None:
        """The point ``lookahead_m`` along the path, or else the nearest in sight back to
        the first corner; None when even the first corner is out of sight."""
        pts = [(float(q2[0]), float(q2[1]))] + [(float(x), float(y)) for x, y in self._corners]
        if self._complete:
            pts.append((float(g2[0]), float(g2[1])))
        first = math.dist(pts[0], pts[1])
        cands = [_walk(pts, self.config.lookahead_m)]
        if math.dist(cands[0], pts[1]) > 1e-9 and self.config.lookahead_m > first:
            cands += [_walk(pts, 0.5 * (self.config.lookahead_m + first)), pts[1][:2]]
        ends = np.asarray(cands)
        hit = blocked(world, np.broadcast_to(q2, ends.shape), ends, off_q)
        ok = np.flatnonzero(~hit)
        return ends[ok[0]].copy() if ok.size else None


def _walk(pts: list[tuple[float, float]], s: float) -> tuple[float, float]:
    """The point at arc length ``s`` along the polyline ``pts`` (its end if shorter)."""
    for (ax, ay), (bx, by) in itertools.pairwise(pts):
        leg = math.hypot(bx - ax, by - ay)
        if s <= leg and leg > 0.0:
            return ax + (bx - ax) * s / leg, ay + (by - ay) * s / leg
        s -= leg
    return pts[-1][0], pts[-1][1]


def _length(q2: Array, corners: Array) -> float:
    pts = np.vstack([q2[None], corners])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
