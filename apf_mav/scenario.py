"""Scenario files: the world a closed-loop run happens in.

A scenario is a TOML file (see ``config/scenarios/``) naming the robot's start, the goal's
and each obstacle's motion, the planner and its parameters, and the capture criterion.
The same file drives the offline runner (``apf-mav scenario run``), the SITL world
simulator and the benchmarks, so all three see the same world.

File layout (2-D vectors are ``[x, y]``, 3-D ``[x, y, z]``; local NED metres)::

    name = "yin2009_fig12"
    description = "..."
    ndim = 2                 # 2 or 3
    duration_s = 12.0
    dt_s = 0.3               # the planner's moving interval
    capture_radius_m = 0.5
    capture_speed_m_s = 0.5

    [robot]
    position = [2.5, 25.0]
    velocity = [0.0, 0.0]
    radius_m = 0.7

    [planner]                # passed to apf_mav.core (validated there); ``model`` selects
    model = "yin2009"        # yin2009 | ge_cui2002 | khatib1986

    [goal]
    motion = "constant_acceleration"   # or "waypoints", "circle"
    position = [10.0, 27.5]
    velocity = [0.4, -0.4]
    acceleration = [0.4, -0.2]

    [[obstacles]]
    id = "obs1"
    motion = "constant_acceleration"
    position = [8.0, 17.0]
    velocity = [2.5, -2.0]
    acceleration = [-0.1, 0.15]
    shape = { type = "sphere", radius = 1.0 }   # or { type = "polygon", vertices = [[x, y], ...] }

Motions, each giving position, velocity and acceleration at time t (seconds from start):

- ``constant_acceleration``: ``position``, ``velocity``, ``acceleration``;
  q(t) = q0 + v0 t + a t^2 / 2.
- ``waypoints``: ``waypoints`` (list of points), ``speed_m_s``, ``loop`` (bool, default
  false): constant speed along straight legs; holds the last point when not looping.
  Acceleration is zero on legs (the corners are velocity steps).
- ``circle``: ``center``, ``radius_m``, ``angular_rate_rad_s``, ``phase_rad``: circular
  motion in the x-y plane at the centre's height.
- ``piecewise_acceleration``: ``position``, ``velocity``, ``segments`` (``{duration_s,
  acceleration}`` each, in turn), then constant velocity.
- ``chaser`` (obstacles only): ``position``, ``velocity``, ``max_speed_m_s``,
  ``max_accel_m_s2``, ``chase_s`` (optional): accelerates at the robot for ``chase_s``
  (or for ever), then brakes to rest. It has no ``at(t)`` (it reacts to the robot): runs
  step it with ``apf_mav.sim.obstacles.ObstacleStates``; the SITL world refuses it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from apf_mav.outcome import ObstacleShapes
from apf_mav.paths import scenarios_dir
from apf_mav.scenario_file import (
    Chaser,
    Circle,
    ConstantAcceleration,
    GoalSpec,
    MotionSpec,
    ObstacleMotionSpec,
    ObstacleSpec,
    PiecewiseAcceleration,
    PlainMotion,
    PolygonShape,
    RobotSpec,
    ScenarioFile,
    Segment,
    SphereShape,
    Vector,
    Waypoints,
)

__all__ = ["Chaser", "Circle", "ConstantAcceleration", "GoalSpec", "Kinematics", "Motion",
           "MotionSpec", "ObstacleMotionSpec", "ObstacleSpec", "ObstacleWorld",
           "PiecewiseAcceleration", "PlainMotion", "PolygonShape", "RobotSpec", "Scenario",
           "ScenarioError", "ScenarioFile", "Segment", "SphereShape", "Vector", "Waypoints",
           "load_scenario", "resolve_scenario"]


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message says where and why."""


@dataclass(frozen=True, slots=True)
class Kinematics:
    """Position, velocity and acceleration at one time, each of shape (ndim,)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


class Motion:
    """A deterministic trajectory: ``at(t)`` gives the kinematics t seconds from start."""

    def __init__(self, spec: PlainMotion | Chaser, ndim: int) -> None:
        self.spec = spec
        self.ndim = ndim
        z = np.zeros(ndim)
        if isinstance(spec, PiecewiseAcceleration | Chaser):
            self._q0 = np.asarray(spec.position, float)
            self._v0 = np.asarray(spec.velocity, float) if spec.velocity is not None else z
        if isinstance(spec, PiecewiseAcceleration):
            # each segment's start t_k, q_k, v_k and acceleration a_k (then coasting)
            self._seg_t, self._seg_q, self._seg_v = [0.0], [self._q0], [self._v0]
            self._seg_a = [np.asarray(p.acceleration, float) for p in spec.segments] + [z]
            for a, piece in zip(self._seg_a, spec.segments, strict=False):
                h = piece.duration_s
                self._seg_q.append(self._seg_q[-1] + self._seg_v[-1] * h + 0.5 * a * h * h)
                self._seg_v.append(self._seg_v[-1] + a * h)
                self._seg_t.append(self._seg_t[-1] + h)
        elif isinstance(spec, ConstantAcceleration):
            self._q0 = np.asarray(spec.position, float)
            self._v0 = np.asarray(spec.velocity, float) if spec.velocity is not None else z
            self._a = np.asarray(spec.acceleration, float) if spec.acceleration is not None else z
        elif isinstance(spec, Waypoints):
            self._pts = np.asarray(spec.waypoints, float)
            if spec.loop and len(self._pts) > 1:
                self._pts = np.vstack([self._pts, self._pts[:1]])
            seg = np.diff(self._pts, axis=0)
            self._len = np.linalg.norm(seg, axis=1)
            self._cum = np.concatenate([[0.0], np.cumsum(self._len)])
        elif isinstance(spec, Circle):
            self._c = np.asarray(spec.center, float)

    @property
    def reactive(self) -> bool:  # a chaser: no at(t)
        return isinstance(self.spec, Chaser)

    def at(self, t: float) -> Kinematics:
        s = self.spec
        if isinstance(s, Chaser):
            raise ScenarioError("a chaser reacts to the robot and has no at(t); evaluate it "
                                "with apf_mav.sim.obstacles.ObstacleStates")
        if isinstance(s, PiecewiseAcceleration):
            k = max(int(np.searchsorted(self._seg_t, t, side="right")) - 1, 0)
            a, h = self._seg_a[k], t - self._seg_t[k]
            return Kinematics(self._seg_q[k] + self._seg_v[k] * h + 0.5 * a * h * h,
                              self._seg_v[k] + a * h, a.copy())
        if isinstance(s, ConstantAcceleration):
            return Kinematics(self._q0 + self._v0 * t + 0.5 * self._a * t * t,
                              self._v0 + self._a * t, self._a.copy())
        if isinstance(s, Waypoints):
            total = float(self._cum[-1])
            zero = np.zeros(self.ndim)
            if total == 0.0:
                return Kinematics(self._pts[0].copy(), zero, zero.copy())
            d = s.speed_m_s * max(t, 0.0)
            if s.loop:
                d = d % total
            elif d >= total:
                return Kinematics(self._pts[-1].copy(), zero, zero.copy())
            k = int(np.searchsorted(self._cum, d, side="right") - 1)
            k = min(max(k, 0), len(self._len) - 1)
            while self._len[k] == 0.0 and k < len(self._len) - 1:
                k += 1
            u = (self._pts[k + 1] - self._pts[k]) / self._len[k]
            return Kinematics(self._pts[k] + u * (d - self._cum[k]), u * s.speed_m_s, zero)
        w, r = s.angular_rate_rad_s, s.radius_m
        th = s.phase_rad + w * t
        pos = self._c.copy()
        vel = np.zeros(self.ndim)
        acc = np.zeros(self.ndim)
        pos[0] += r * math.cos(th)
        pos[1] += r * math.sin(th)
        vel[0], vel[1] = -r * w * math.sin(th), r * w * math.cos(th)
        acc[0], acc[1] = -r * w * w * math.cos(th), -r * w * w * math.sin(th)
        return Kinematics(pos, vel, acc)


@dataclass(frozen=True, slots=True)
class ObstacleWorld:
    id: str
    motion: Motion
    shape: SphereShape | PolygonShape

    @property
    def radius_m(self) -> float:
        """Bounding radius (sphere radius; polygon circumradius about its position)."""
        if isinstance(self.shape, SphereShape):
            return self.shape.radius
        return float(np.max(np.linalg.norm(np.asarray(self.shape.vertices), axis=1)))


@dataclass(frozen=True, slots=True)
class Scenario:
    """A loaded scenario: the validated file plus ready-to-evaluate motions."""

    spec: ScenarioFile
    goal: Motion
    obstacles: tuple[ObstacleWorld, ...]
    source: Path | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def ndim(self) -> int:
        return self.spec.ndim

    @property
    def reactive(self) -> bool:  # an obstacle is a chaser
        return any(o.motion.reactive for o in self.obstacles)

    def shapes(self) -> ObstacleShapes:
        """The obstacles' shapes for :mod:`apf_mav.outcome`'s clearance."""
        return ObstacleShapes(
            np.array([o.shape.radius if isinstance(o.shape, SphereShape) else 0.0
                      for o in self.obstacles], float),
            tuple(np.asarray(o.shape.vertices, float) if isinstance(o.shape, PolygonShape)
                  else None for o in self.obstacles))

    @classmethod
    def from_spec(cls, spec: ScenarioFile, source: Path | None = None) -> Scenario:
        n = spec.ndim
        return cls(spec=spec, goal=Motion(spec.goal.motion, n),
                   obstacles=tuple(ObstacleWorld(o.id, Motion(o.motion, n), o.shape)
                                   for o in spec.obstacles),
                   source=source)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: Path | None = None) -> Scenario:
        try:
            spec = ScenarioFile.model_validate(data)
        except ValidationError as exc:
            where = f"{source}: " if source else ""
            raise ScenarioError(f"{where}invalid scenario:\n{_explain(exc)}") from None
        return cls.from_spec(spec, source)


def _explain(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        lines.append(f"  {loc}: {err['msg']}")
    return "\n".join(lines)


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A path as given if it exists, else ``config/scenarios/<name>.toml``."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for cand in (scenarios_dir() / f"{name_or_path}.toml", scenarios_dir() / str(name_or_path)):
        if cand.exists():
            return cand
    known = ", ".join(sorted(q.stem for q in scenarios_dir().glob("*.toml")))
    raise ScenarioError(f"no scenario file or name {str(name_or_path)!r}; known names: {known}")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by path or by name (``yin2009_fig12``)."""
    path = resolve_scenario(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return Scenario.from_dict(data, source=path)
