"""Local minimum: detect a trap, wait, escape by following the obstacle's wall, return.

Yin et al. 2009, section 2.4: when robot, obstacle and goal move along one line with the
obstacle between (Fig. 5), attraction and repulsion balance and the robot is trapped. The
paper's policy, implemented here as a small state machine driven once per planner tick:

``field``
    The plain field. A *trap* is declared when, over the last ``window_s`` seconds,
    the distance to the goal fell by less than ``progress_m`` while the robot is farther
    than ``goal_radius_m`` from the goal **and** an obstacle within the influence range
    rho_0 blocks the straight line to the goal (its disc, grown by the robot radius and
    half the standoff, meets the segment robot-goal; a polygon (prism) is taken as the
    polygon, not its enclosing circle: the segment passes within R_rob + standoff / 2 of
    it). Lag behind a moving goal with a clear line of sight is not a trap: the attractive
    field alone has no local minimum.
``waiting``
    "Keep the robot moving according to the total virtual force as usual and wait for the
    goal or obstacles to change their motion": the field is followed unchanged for
    ``wait_s`` seconds. If the trap dissolves (progress resumes or the line clears) the
    monitor returns to ``field``; if not, the configuration is taken as quasi-static and
``escape``
    wall following around the blocking obstacle (the paper's suggested static recovery):
    the goal of the attraction is replaced by a carrot on the circle of radius
    ``R_obs + R_rob + lm_standoff_m`` about the obstacle's centre, 45 degrees ahead of the
    robot's bearing, on the side that turns the robot toward the goal by the shorter way
    (counter-clockwise on a tie). The carrot moves with the obstacle (its velocity and
    acceleration), so the attraction also matches the obstacle's motion. Around a polygon
    the carrot walks its wall instead: on the polygon grown by ``R_rob + standoff_m``
    (straight offset edges, round corners), an arc length ``pi/4 (R + r_eq)`` ahead of
    the robot's projection (``r_eq = sqrt(area / pi)``: the circle's 45 degrees for a
    round shape). The repulsion stays on. The escape ends, back to ``field``, when the
    line of sight to the goal is clear of the obstacle, or after ``escape_timeout_s``.

Circling is done in the x-y plane (north-east); in 3-D the carrot is at the robot's own
height (z). Times are the planner's ``t`` in seconds; the monitor is
deterministic and holds only the recent goal distances and its mode.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from apf_mav.core.geometry import closest_point_polygon_unchecked, segment_polygon_distance
from apf_mav.core.params import LocalMinimumConfig
from apf_mav.core.types import TargetState

FIELD, WAITING, ESCAPE = "field", "waiting", "escape"
CARROT_LEAD_RAD = math.pi / 4.0


@dataclass(frozen=True, slots=True)
class ObstacleView:
    """What the monitor needs of m obstacles: centres (m, n) m, velocities (m, n) m/s,
    accelerations (m, n) m/s^2, bounding radii (m,) m, surface clearances (m,) m and the
    polygons (``None``, or m entries each ``None`` or (v, 2) vertices relative to
    ``pos``, convex: as :class:`~apf_mav.core.types.Obstacles`)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    radius_m: np.ndarray
    clearance_m: np.ndarray
    polygons: tuple[np.ndarray | None, ...] | None = None

    def polygon(self, idx: int) -> np.ndarray | None:
        return None if self.polygons is None else self.polygons[idx]


@dataclass(frozen=True, slots=True)
class Guidance:
    """The monitor's answer: the mode and the target the attraction should use."""

    mode: str
    target: TargetState


def segment_distance(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (m,) from each of ``points`` (m, n) to the segment from ``a`` to ``b``."""
    ab = b - a
    denom = float(ab @ ab)
    if denom == 0.0:
        return np.linalg.norm(points - a, axis=1)
    s = np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


class LocalMinimumMonitor:
    """Section 2.4 trap detection, waiting and wall-following escape (see module doc).

    Parameters
    ----------
    config : LocalMinimumConfig
        The ``[planner.local_minimum]`` settings.
    robot_radius_m : float
        R_rob, m.
    ndim : int
        2 or 3.
    influence_range_m : float
        rho_0 of the field in use: only obstacles this close (surface to surface) can trap.
    """

    def __init__(self, config: LocalMinimumConfig, robot_radius_m: float, ndim: int,
                 influence_range_m: float) -> None:
        self.config = config
        self.robot_radius_m = robot_radius_m
        self.ndim = ndim
        self.influence_range_m = influence_range_m
        self.mode = FIELD
        self._history: deque[tuple[float, float]] = deque()
        self._since = 0.0
        self._blocker = -1
        self._side = 1.0

    def reset(self) -> None:
        self.mode = FIELD
        self._history.clear()
        self._blocker = -1

    def update(self, t: float, q: np.ndarray, goal: TargetState,
               obstacles: ObstacleView) -> Guidance:
        """Advance the state machine at time ``t`` (s); return the mode and the target."""
        c = self.config
        if not c.enabled:
            return Guidance(FIELD, goal)
        dist = float(np.linalg.norm(goal.pos_m - q))
        self._remember(t, dist)
        if self.mode == ESCAPE:
            if (self._blocker >= len(obstacles.radius_m)
                    or not self._blocks(q, goal.pos_m, obstacles, self._blocker, in_range=False)
                    or t - self._since >= c.escape_timeout_s):
                self._enter(FIELD, t)
                return Guidance(FIELD, goal)
            return Guidance(ESCAPE, self._carrot(q, goal, obstacles))
        blocker = self._trap(q, goal, obstacles, dist)
        if self.mode == FIELD and blocker >= 0:
            self._enter(WAITING, t)
        elif self.mode == WAITING and blocker < 0:
            self._enter(FIELD, t)
        elif self.mode == WAITING and t - self._since >= c.wait_s:
            self._blocker = blocker
            self._side = self._choose_side(q, goal.pos_m, _centre(obstacles, blocker))
            self._enter(ESCAPE, t)
            return Guidance(ESCAPE, self._carrot(q, goal, obstacles))
        return Guidance(self.mode, goal)

    # -- internals -----------------------------------------------------------------------

    def _enter(self, mode: str, t: float) -> None:
        if mode == FIELD and self.mode == ESCAPE:
            self._history.clear()  # a fresh window before the next trap
        self.mode = mode
        self._since = t

    def _remember(self, t: float, dist: float) -> None:
        self._history.append((t, dist))
        while len(self._history) > 2 and t - self._history[1][0] >= self.config.window_s:
            self._history.popleft()

    def _trap(self, q: np.ndarray, goal: TargetState, obs: ObstacleView, dist: float) -> int:
        """Index of the obstacle trapping the robot, or -1 when not trapped."""
        c = self.config
        if dist <= c.goal_radius_m or len(obs.radius_m) == 0 or not self._history:
            return -1
        t0, d0 = self._history[0]
        t_now = self._history[-1][0]
        if t_now - t0 < c.window_s - 1e-9 or d0 - dist >= c.progress_m:
            return -1
        blocking = [idx for idx in range(len(obs.radius_m))
                    if self._blocks(q, goal.pos_m, obs, idx, in_range=True)]
        if not blocking:
            return -1
        return min(blocking, key=lambda idx: float(obs.clearance_m[idx]))

    def _blocks(self, q: np.ndarray, g: np.ndarray, obs: ObstacleView, idx: int,
                in_range: bool) -> bool:
        c = self.config
        if in_range and obs.clearance_m[idx] > self.influence_range_m:
            return False
        verts = obs.polygon(idx)
        if verts is not None:
            gap = segment_polygon_distance(q, g, obs.pos[idx], verts)
            return gap < self.robot_radius_m + 0.5 * c.standoff_m
        grown = obs.radius_m[idx] + self.robot_radius_m + 0.5 * c.standoff_m
        return bool(segment_distance(q, g, obs.pos[idx:idx + 1])[0] < grown)

    @staticmethod
    def _choose_side(q: np.ndarray, g: np.ndarray, center: np.ndarray) -> float:
        """+1 counter-clockwise (x toward y), -1 clockwise: the shorter way round to g."""
        r, w = q[:2] - center[:2], g[:2] - center[:2]
        cross = float(r[0] * w[1] - r[1] * w[0])
        if abs(cross) <= 1e-9 * (float(np.linalg.norm(r)) * float(np.linalg.norm(w)) + 1e-12):
            return 1.0
        return 1.0 if cross > 0.0 else -1.0

    def _carrot(self, q: np.ndarray, goal: TargetState, obs: ObstacleView) -> TargetState:
        idx, c = self._blocker, self.config
        verts = obs.polygon(idx)
        if verts is not None:
            pos = q.copy()
            pos[:2] = wall_carrot(q[:2], obs.pos[idx][:2], verts,
                                  self.robot_radius_m + c.standoff_m, self._side)
            return TargetState(pos, obs.vel[idx].copy(), obs.acc[idx].copy())
        center = obs.pos[idx]
        radius = obs.radius_m[idx] + self.robot_radius_m + c.standoff_m
        rel = q[:2] - center[:2]
        bearing = math.atan2(float(rel[1]), float(rel[0])) if np.any(rel) else 0.0
        ang = bearing + self._side * CARROT_LEAD_RAD
        pos = center.copy()
        pos[0] += radius * math.cos(ang)
        pos[1] += radius * math.sin(ang)
        if self.ndim == 3:
            pos[2] = q[2]
        return TargetState(pos, obs.vel[idx].copy(), obs.acc[idx].copy())


def _centre(obs: ObstacleView, idx: int) -> np.ndarray:
    """The obstacle's centre for choosing a side: its centroid if a polygon."""
    verts = obs.polygon(idx)
    if verts is None:
        return np.asarray(obs.pos[idx])
    out = np.array(obs.pos[idx], dtype=float)
    out[:2] += verts.mean(axis=0)
    return out


def wall_carrot(q: np.ndarray, origin: np.ndarray, vertices: np.ndarray, grow_m: float,
                side: float) -> np.ndarray:
    """The escape carrot (x, y) on a convex polygon grown by ``grow_m``, walked from the
    robot's projection by ``pi/4 (grow_m + sqrt(area / pi))`` counter-clockwise
    (``side`` +1) or clockwise (-1). ``vertices`` (v, 2) relative to ``origin`` (2,)."""
    verts = np.asarray(vertices, dtype=float) + origin
    area2 = float(np.sum(verts[:, 0] * np.roll(verts[:, 1], -1)
                         - np.roll(verts[:, 0], -1) * verts[:, 1]))
    if area2 < 0.0:
        verts = verts[::-1]                                   # counter-clockwise
    edge = np.roll(verts, -1, axis=0) - verts
    length = np.linalg.norm(edge, axis=1)
    out_n = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / length[:, None]  # right of CCW
    ang_out = np.arctan2(out_n[:, 1], out_n[:, 0])
    turn = np.mod(np.roll(ang_out, -1) - ang_out, 2.0 * math.pi)   # exterior angle at i+1
    arc = grow_m * turn
    starts = np.concatenate([[0.0], np.cumsum(length + arc)[:-1]])  # edge i, then arc
    total = float(np.sum(length + arc))
    # where the robot projects: on an edge's offset, or on a corner's arc
    res = closest_point_polygon_unchecked(q, np.zeros(2), verts)
    rel = res.point - verts
    t = np.clip(np.einsum("ij,ij->i", rel, edge) / (length * length), 0.0, 1.0)
    i = int(np.argmin(np.linalg.norm(rel - t[:, None] * edge, axis=1)))
    if 1e-9 < t[i] < 1.0 - 1e-9:
        s0 = starts[i] + t[i] * length[i]
    else:                                   # a corner: the arc after edge j
        j = (i - 1) % len(verts) if t[i] <= 1e-9 else i
        phi = math.atan2(float(res.normal[1]), float(res.normal[0])) - ang_out[j]
        phi = (phi + math.pi) % (2.0 * math.pi) - math.pi          # in [-pi, pi)
        s0 = starts[j] + length[j] + grow_m * float(np.clip(phi, 0.0, turn[j]))
    lead = CARROT_LEAD_RAD * (grow_m + math.sqrt(abs(area2) / (2.0 * math.pi)))
    s1 = (s0 + side * lead) % total
    i = int(np.searchsorted(starts, s1, side="right") - 1)
    along = s1 - starts[i]
    if along <= length[i]:
        return np.asarray(verts[i] + edge[i] * (along / length[i]) + grow_m * out_n[i])
    phi = ang_out[i] + (along - length[i]) / grow_m if grow_m > 0.0 else ang_out[i]
    corner = verts[(i + 1) % len(verts)]
    return np.asarray(corner + grow_m * np.array([math.cos(phi), math.sin(phi)]))
