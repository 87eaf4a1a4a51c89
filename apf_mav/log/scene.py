"""The flight log's Foxglove 3-D scene: ``/viz/scene``, ``/viz/robot``, ``/viz/goal``,
``/viz/tf`` (Foxglove's well-known schemas, JSON encoded).

Everything is in the ``ned`` frame (local NED metres, the vehicle's origin). ``/viz/tf``
places it under ``enu`` (x east, y north, z up: a rotation of 180 degrees about the
north-east diagonal), so Foxglove's 3-D panel with display frame ``enu`` shows north up
and east to the right, seen from above. The scene: the robot (a sphere of the planner's
robot radius, with an arrow along its velocity), the goal, each obstacle (a sphere of
its inflated radius, or its convex polygon as a line loop; orange while its repulsion
acts). A 2-D plan's goal and obstacles are drawn at the robot's altitude. Written at
``[log] scene_hz`` (on the tick's clock), positions to the millimetre.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.tick import TickInputs, TickOutputs
from apf_mav.log import schemas as S
from apf_mav.log.common import logged_obstacles, obstacle_ids, time_of

Message = tuple[str, dict[str, Any]]

_ROBOT = {"r": 0.12, "g": 0.47, "b": 0.71, "a": 0.7}
_GOAL = {"r": 0.17, "g": 0.63, "b": 0.17, "a": 0.9}
_OBSTACLE = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.5}
_REPULSING = {"r": 1.0, "g": 0.5, "b": 0.05, "a": 0.7}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_NED_IN_ENU = {"x": math.sqrt(0.5), "y": math.sqrt(0.5), "z": 0.0, "w": 0.0}
_TF_PERIOD_S = 1.0


def _v(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": round(x, 3), "y": round(y, 3), "z": round(z, 3)}


def _pose(p: tuple[float, float, float], q: dict[str, float] = _IDENTITY) -> dict[str, Any]:
    return {"position": _v(*p), "orientation": q}


def _yaw(vx: float, vy: float) -> dict[str, float]:
    """Rotation about NED's z (down) by the heading of (north, east) velocity."""
    half = 0.5 * math.atan2(vy, vx)
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def _entity(stamp: dict[str, int], ident: str, **prims: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "timestamp": stamp, "frame_id": S.FRAME_NED, "id": ident,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
        "triangles": [], "texts": [], "models": []}
    out.update(prims)
    return out


def _sphere(p: tuple[float, float, float], radius: float, color: dict[str, float]
            ) -> dict[str, Any]:
    d = 2.0 * max(radius, 0.05)
    return {"pose": _pose(p), "size": _v(d, d, d), "color": color}


class Scene:
    """Builds the scene messages of one tick."""

    def __init__(self, cfg: CompanionConfig, rate_hz: float) -> None:
        self.ndim = cfg.vehicle.ndim
        self.robot_radius_m = cfg.planner_config.vehicle.robot_radius_m
        self.period_s = 1.0 / rate_hz
        self._next_s = -math.inf
        self._next_tf_s = -math.inf

    def messages(self, inp: TickInputs, out: TickOutputs) -> list[Message]:
        mono = inp.clock.mono_s
        if mono < self._next_s - 1e-6:
            return []
        self._next_s += self.period_s  # keep the phase; after a gap, start again from now
        if self._next_s <= mono:
            self._next_s = mono + self.period_s
        wall = inp.clock.wall_s
        stamp = time_of(wall)
        msgs: list[Message] = []
        if wall >= self._next_tf_s:  # the first tick, then about every second
            self._next_tf_s = wall + _TF_PERIOD_S
            msgs.append((S.TOPIC_TF, {"timestamp": stamp, "parent_frame_id": S.FRAME_ENU,
                                      "child_frame_id": S.FRAME_NED,
                                      "translation": _v(0, 0, 0), "rotation": _NED_IN_ENU}))
        tel = inp.telemetry if out.position_ok else None
        z = float(tel.pos_ned_m[2]) if tel is not None else 0.0
        entities = []
        if tel is not None:
            p = tuple(float(c) for c in tel.pos_ned_m)
            vel = tel.vel_ned_m_s
            q = _yaw(float(vel[0]), float(vel[1]))
            speed = float(np.linalg.norm(vel))
            arrows = [] if speed < 0.05 else [{
                "pose": _pose((p[0], p[1], p[2]), q), "shaft_length": speed,
                "shaft_diameter": 0.1, "head_length": 0.3, "head_diameter": 0.25,
                "color": _ROBOT}]
            entities.append(_entity(stamp, "robot",
                                    spheres=[_sphere((p[0], p[1], p[2]), self.robot_radius_m,
                                                     _ROBOT)], arrows=arrows))
            msgs.append((S.TOPIC_ROBOT, {"timestamp": stamp, "frame_id": S.FRAME_NED,
                                         "pose": _pose((p[0], p[1], p[2]), q)}))
        view = out.view
        if view.goal_pos_ned_m is not None:
            g = [float(c) for c in view.goal_pos_ned_m]
            gp = (g[0], g[1], z if self.ndim == 2 else g[2])
            entities.append(_entity(stamp, "goal", spheres=[_sphere(gp, 0.3, _GOAL)]))
            msgs.append((S.TOPIC_GOAL, {"timestamp": stamp, "frame_id": S.FRAME_NED,
                                        "pose": _pose(gp)}))
        obs = view.obstacles
        active = (np.asarray(out.plan.active, dtype=bool).tolist() if out.plan is not None
                  else [])
        polys = obs.polygons or (None,) * len(obs)
        ids = obstacle_ids(obs.ids, len(obs))
        vehicle = None if inp.telemetry is None else inp.telemetry.pos_ned_m
        for j in logged_obstacles(obs.pos_m, vehicle).tolist():  # the nearest, when many
            ident, pos, r, poly = ids[j], obs.pos_m[j].tolist(), float(obs.radius_m[j]), polys[j]
            colour = _REPULSING if j < len(active) and active[j] else _OBSTACLE
            centre = (pos[0], pos[1], z if self.ndim == 2 else pos[2])
            if poly is None:
                entities.append(_entity(stamp, f"obstacle/{ident}",
                                        spheres=[_sphere(centre, r, colour)]))
            else:
                pts = [_v(x, y, 0.0) for x, y in np.asarray(poly).tolist()]
                entities.append(_entity(stamp, f"obstacle/{ident}", lines=[{
                    "type": 1, "pose": _pose(centre), "thickness": 0.1,
                    "scale_invariant": False, "points": pts, "color": colour, "colors": [],
                    "indices": []}]))
        msgs.append((S.TOPIC_SCENE, {
            "deletions": [{"timestamp": stamp, "type": 1, "id": ""}],  # ALL, then these
            "entities": entities}))
        return msgs
