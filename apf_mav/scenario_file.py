"""The scenario file's schema: pydantic models of the TOML layout :mod:`apf_mav.scenario`
describes (shapes, motions, goal, obstacles, robot, the file), strict and frozen.

Split from :mod:`apf_mav.scenario`, which re-exports every name here and turns the
models into ready-to-evaluate motions (:class:`~apf_mav.scenario.Scenario`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from apf_mav.core.geometry import validate_polygon

Vector = list[float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SphereShape(_Strict):
    type: Literal["sphere"]
    radius: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class PolygonShape(_Strict):
    """A convex polygon (a vertical prism in 3-D), vertices relative to the position."""

    type: Literal["polygon"]
    vertices: Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]],
                        Field(min_length=3)]

    @field_validator("vertices")
    @classmethod
    def _convex(cls, vertices: list[list[float]]) -> list[list[float]]:
        validate_polygon(vertices)  # ValueError: non-convex, self-intersecting, collinear
        return vertices


class ConstantAcceleration(_Strict):
    motion: Literal["constant_acceleration"]
    position: Vector
    velocity: Vector | None = None
    acceleration: Vector | None = None


class Waypoints(_Strict):
    motion: Literal["waypoints"]
    waypoints: Annotated[list[Vector], Field(min_length=1)]
    speed_m_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    loop: bool = False


class Circle(_Strict):
    motion: Literal["circle"]
    center: Vector
    radius_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    angular_rate_rad_s: Annotated[float, Field(allow_inf_nan=False)]
    phase_rad: float = 0.0


class Segment(_Strict):
    duration_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    acceleration: Vector


class PiecewiseAcceleration(_Strict):
    motion: Literal["piecewise_acceleration"]
    position: Vector
    velocity: Vector | None = None
    segments: Annotated[list[Segment], Field(min_length=1)]


class Chaser(_Strict):
    motion: Literal["chaser"]
    position: Vector
    velocity: Vector | None = None
    max_speed_m_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    max_accel_m_s2: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    chase_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _speed(self) -> Chaser:
        if self.velocity is not None and math.hypot(*self.velocity) > self.max_speed_m_s:
            raise ValueError(f"chaser velocity {self.velocity} is faster than its "
                             f"max_speed_m_s = {self.max_speed_m_s}")
        return self


PlainMotion = ConstantAcceleration | Waypoints | Circle | PiecewiseAcceleration
MotionSpec = Annotated[PlainMotion, Field(discriminator="motion")]
ObstacleMotionSpec = Annotated[PlainMotion | Chaser, Field(discriminator="motion")]


class GoalSpec(_Strict):
    motion: MotionSpec

    @model_validator(mode="before")
    @classmethod
    def _wrap(cls, data: Any) -> Any:
        return {"motion": data} if isinstance(data, dict) and "motion" in data and not isinstance(
            data["motion"], dict) else data


class ObstacleSpec(_Strict):
    id: Annotated[str, Field(min_length=1, max_length=64)]
    motion: ObstacleMotionSpec
    shape: Annotated[SphereShape | PolygonShape, Field(discriminator="type")] = SphereShape(
        type="sphere", radius=0.0)

    @model_validator(mode="before")
    @classmethod
    def _wrap(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("motion"), str):
            data = dict(data)
            ident = data.pop("id", None)
            shape = data.pop("shape", None)
            out: dict[str, Any] = {"id": ident, "motion": data}
            if shape is not None:
                out["shape"] = shape
            return out
        return data


class RobotSpec(_Strict):
    position: Vector
    velocity: Vector | None = None
    radius_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.5


class ScenarioFile(_Strict):
    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    ndim: Literal[2, 3] = 2
    duration_s: Annotated[float, Field(gt=0.0, le=3600.0)]
    dt_s: Annotated[float, Field(gt=0.0, le=10.0)]
    capture_radius_m: Annotated[float, Field(gt=0.0)] = 0.5
    capture_speed_m_s: Annotated[float, Field(gt=0.0)] = 0.5
    robot: RobotSpec
    planner: dict[str, Any] = Field(default_factory=lambda: {"model": "yin2009"})
    goal: GoalSpec
    obstacles: list[ObstacleSpec] = Field(default_factory=list)
    sitl: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _dims(self) -> ScenarioFile:
        n = self.ndim

        def check(where: str, vec: Vector | None) -> None:
            if vec is not None and len(vec) != n:
                raise ValueError(f"{where} has {len(vec)} components, ndim = {n} needs {n}")
            if vec is not None and not all(math.isfinite(x) for x in vec):
                raise ValueError(f"{where} must be finite")

        check("robot.position", self.robot.position)
        check("robot.velocity", self.robot.velocity)
        for label, m in [("goal", self.goal.motion)] + [
                (f"obstacles[{i}] ({o.id})", o.motion) for i, o in enumerate(self.obstacles)]:
            if isinstance(m, ConstantAcceleration | Chaser | PiecewiseAcceleration):
                check(f"{label}.position", m.position)
                check(f"{label}.velocity", m.velocity)
                if isinstance(m, ConstantAcceleration):
                    check(f"{label}.acceleration", m.acceleration)
                if isinstance(m, PiecewiseAcceleration):
                    for k, seg in enumerate(m.segments):
                        check(f"{label}.segments[{k}].acceleration", seg.acceleration)
            elif isinstance(m, Waypoints):
                for k, w in enumerate(m.waypoints):
                    check(f"{label}.waypoints[{k}]", w)
            else:
                check(f"{label}.center", m.center)
        ids = [o.id for o in self.obstacles]
        if len(set(ids)) != len(ids):
            raise ValueError(f"obstacle ids must be unique, got {ids}")
        return self
