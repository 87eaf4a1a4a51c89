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
   radius plus ``clearance_m`` (:mod:`apf_mav.core.visibility`); then, if the segment to
   the goal enters a grown polygon, the shortest path on the visibility graph (A*, at most
   ``max_expansions`` expansions);
2. between replans the path is kept and pulled tight: a corner is dropped once the next
   one (or the goal) is in sight;
3. the carrot is the point ``lookahead_m`` along the path from the robot, or the nearest
   point back to the first corner that is in sight; its velocity and acceleration are
   zero. When no corner is left (the goal in sight), or no path exists in the map, the
   answer is None and the planner uses the goal and the section 2.4 monitor as before.

Termination
-----------
*Each tick is bounded.* Selection is O(M) in the obstacle count (``argpartition``); the
map has at most ``max_obstacles`` polygons of at most ``K = max(circle_sides, v + 3v)``
half-planes (``v`` a polygon's vertex count: each corner adds at most 3 tangents); A*
expands at most ``max_expansions`` nodes, each expansion one vectorised test of at most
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

import math

import numpy as np
from numpy.typing import NDArray

from apf_mav.core.reach_config import SubgoalConfig
from apf_mav.core.types import Obstacles, TargetState
from apf_mav.core.visibility import (
    PlanarMap,
    blocked_by,
    build_map,
    offsets_from,
    shortest_path,
)

Array = NDArray[np.float64]
SUBGOAL = "subgoal"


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
        self._t_plan = -math.inf
        self._best = (math.inf, 0.0)          # (path length, since when)
        self._stalls = 0
        self._gave_up_at: Array | None = None

    @property
    def stalls(self) -> int:
        """Stalls counted so far (see the module docstring)."""
        return self._stalls

    def update(self, t: float, q: Array, goal: TargetState, obstacles: Obstacles,
               clearance_m: Array) -> TargetState | None:
        """The carrot to track at time ``t`` (s), or None to track the goal itself."""
        c = self.config
        g2, q2 = goal.pos_m[:2], q[:2]
        if self._gave_up_at is not None:
            if float(np.linalg.norm(g2 - self._gave_up_at)) <= c.lookahead_m:
                return None
            self._gave_up_at, self._stalls = None, 0
        if t - self._t_plan >= 1.0 / c.rate_hz - 1e-9:
            self._replan(t, q, g2, obstacles, clearance_m)
        world = self._map
        if world is None or self._corners.shape[0] == 0:
            return None
        off_q = offsets_from(q2, world)
        self._pull_tight(q2, g2, world, off_q)
        if self._corners.shape[0] == 0:
            return None
        carrot = self._carrot(q2, g2, world, off_q)
        if carrot is None:                      # the first corner went out of sight
            self._replan(t, q, g2, obstacles, clearance_m)
            if self._map is None or self._corners.shape[0] == 0:
                return None
            carrot = self._carrot(q2, g2, self._map, offsets_from(q2, self._map))
            if carrot is None:
                return None
        pos = goal.pos_m.copy()
        pos[:2] = carrot
        zero = np.zeros_like(pos)
        return TargetState(pos, zero, zero.copy())

    # -- internals -----------------------------------------------------------------------

    def _replan(self, t: float, q: Array, g2: Array, obs: Obstacles,
                clearance_m: Array) -> None:
        c = self.config
        self._t_plan = t
        world = self._build(q, obs, clearance_m)
        self._map = world
        q2 = q[:2]
        if world is None or not np.any(blocked_by(
                q2[None], g2[None], world.normals,
                np.minimum(offsets_from(q2, world), offsets_from(g2, world)))):
            self._corners = np.zeros((0, 2))
            self._best = (math.inf, t)
            return
        found = shortest_path(q2, g2, world, c.max_expansions)
        if not found.found:
            self._corners = np.zeros((0, 2))
            return
        self._corners = found.corners[:-1]
        length = _length(q2, found.corners)
        best, since = self._best
        if length < best - c.progress_m or not math.isfinite(best):
            self._best = (length, t)
        elif t - since >= c.stall_s:
            self._stalls += 1
            self._best = (length, t)
            if self._stalls > c.max_stalls:
                self._gave_up_at = g2.copy()
                self._corners = np.zeros((0, 2))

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
        grow = self.robot_radius_m + c.clearance_m * (1 + self._stalls)
        world = build_map(None if self.ndim == 2 else float(q[2]), obs.pos_m, obs.radius_m,
                          obs.polygons, idx.astype(np.int64), grow, self.robot_radius_m,
                          c.circle_sides)
        return world if len(world) else None

    def _pull_tight(self, q2: Array, g2: Array, world: PlanarMap, off_q: Array) -> None:
        """Drop leading corners while the one after (or the goal) is in sight."""
        while self._corners.shape[0]:
            nxt = self._corners[1] if self._corners.shape[0] > 1 else g2
            off = off_q if self._corners.shape[0] > 1 else np.minimum(
                off_q, offsets_from(g2, world))
            if np.any(blocked_by(q2[None], nxt[None], world.normals, off)):
                return
            self._corners = self._corners[1:]

    def _carrot(self, q2: Array, g2: Array, world: PlanarMap, off_q: Array) -> Array | None:
        """The point ``lookahead_m`` along the path, or the nearest in sight back to the
        first corner; None when even the first corner is out of sight."""
        pts = np.vstack([q2[None], self._corners, g2[None]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        first = float(cum[1])
        want = min(self.config.lookahead_m, float(cum[-1]))
        tries = np.unique(np.clip([want, 0.5 * (want + first), first], 0.0, None))[::-1]
        cand = np.array([_along(pts, cum, s) for s in tries])
        hit = np.any(blocked_by(np.broadcast_to(q2, cand.shape), cand, world.normals, off_q),
                     axis=1)
        ok = np.flatnonzero(~hit)
        return cand[ok[0]] if ok.size else None


def _length(q2: Array, corners: Array) -> float:
    pts = np.vstack([q2[None], corners])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def _along(pts: Array, cum: Array, s: float) -> Array:
    i = int(min(np.searchsorted(cum, s, side="right") - 1, pts.shape[0] - 2))
    frac = 0.0 if cum[i + 1] == cum[i] else (s - cum[i]) / (cum[i + 1] - cum[i])
    return np.asarray(pts[i] + min(max(frac, 0.0), 1.0) * (pts[i + 1] - pts[i]))
