"""The world's plan: which vehicles fly the scenario, and the tracks it publishes.

Split from :mod:`sitl.world` (which re-exports the public names): each vehicle's start,
goal and radius from the scenario (:func:`plan_vehicles`), where its autopilot starts
(:func:`initial_position_ned`), what the world reads from a mock autopilot's truth, and
one published track's key, id, role, motion and message (:class:`WorldTrack`,
:func:`track_payload`), the sensor that measures them and their true kinematics at a
sample (:func:`true_kinematics`).

Frames. The scenario's coordinates *are* the vehicle's local NED (metres, origin = the
autopilot's home): each vehicle's autopilot is started at its scenario start position
(``initial_position_ned``, :func:`initial_position_ned`), so world and vehicle share the
origin. A 2-D scenario's (x, y) are (north, east); its tracks get z = ``plane_z_ned_m``
and the monitor compares horizontal positions and velocities only, whatever altitude a
multicopter flies at. A vehicle starts on the ground: z = 0 in 2-D, the scenario's z in 3-D.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from apf_mav.io.encode import encode_track
from apf_mav.io.zenoh_io import key_goal, key_obstacle
from apf_mav.scenario import Kinematics, Motion, PolygonShape, Scenario
from sitl.config import ScenarioSitlExtras, WorldConfig
from sitl.geo import GeoFrame, global_track
from sitl.monitor import TruthSample, VehiclePlan
from sitl.sensor import SensorSettings, TrackSample, TrackSensor

_ENGAGED_MODES = ("OFFBOARD", "GUIDED")


class VehicleTruth(Protocol):
    """What the world reads from a mock autopilot's ``truth()`` (local NED, SI)."""

    @property
    def pos_ned_m(self) -> Any: ...
    @property
    def vel_ned_m_s(self) -> Any: ...
    @property
    def acc_ned_m_s2(self) -> Any: ...
    @property
    def armed(self) -> bool: ...
    @property
    def mode(self) -> Any: ...


TruthSource = Callable[[], VehicleTruth]


def plan_vehicles(scenario: Scenario, names: Sequence[str],
                  robot_radius_m: float | None = None) -> list[VehiclePlan]:
    """Each named vehicle's start, goal and radius, from the scenario.

    A scenario with ``[[sitl.vehicles]]`` gives each vehicle (by name) its own start and,
    optionally, goal motion and radius (defaults: the scenario's goal and robot radius).
    Otherwise the scenario has one robot, and exactly one vehicle may fly it.

    Raises
    ------
    ValueError
        A name the scenario does not know, or several vehicles for a one-robot scenario.
    """
    spec = scenario.spec
    extras = ScenarioSitlExtras.model_validate(spec.sitl)
    default_r = spec.robot.radius_m if robot_radius_m is None else robot_radius_m
    if not extras.vehicles:
        if len(names) != 1:
            raise ValueError(
                f"scenario {scenario.name!r} describes one robot but {len(names)} vehicles "
                f"were configured ({list(names)}); describe each in [[sitl.vehicles]] of "
                "the scenario file (name, start, goal)")
        return [VehiclePlan(names[0], np.asarray(spec.robot.position, float), scenario.goal,
                            default_r)]
    by_name = {v.name: v for v in extras.vehicles}
    plans = []
    for name in names:
        v = by_name.get(name)
        if v is None:
            raise ValueError(f"vehicle {name!r} is not in scenario {scenario.name!r}'s "
                             f"[[sitl.vehicles]]; known: {sorted(by_name)}")
        if len(v.start) != spec.ndim:
            raise ValueError(f"scenario {scenario.name!r}: sitl.vehicles {name!r}.start has "
                             f"{len(v.start)} components, ndim = {spec.ndim}")
        goal = Motion(v.goal, spec.ndim) if v.goal is not None else scenario.goal
        radius = v.radius_m if (v.radius_m is not None and robot_radius_m is None) else default_r
        plans.append(VehiclePlan(name, np.asarray(v.start, float), goal, radius))
    return plans


def initial_position_ned(plan: VehiclePlan) -> tuple[float, float, float]:
    """Where the vehicle's autopilot starts, local NED m (2-D: on the ground, z = 0)."""
    p = [0.0, 0.0, 0.0]
    for i, x in enumerate(plan.start_pos[:3]):
        p[i] = float(x)
    return (p[0], p[1], p[2])


def truth_sample(truth: VehicleTruth) -> TruthSample:
    """A mock autopilot's truth as the monitor's (3,) NED arrays."""
    return TruthSample(np.asarray(truth.pos_ned_m, float).reshape(3),
                       np.asarray(truth.vel_ned_m_s, float).reshape(3),
                       np.asarray(truth.acc_ned_m_s2, float).reshape(3))


def is_engaged(truth: VehicleTruth) -> bool:
    """Armed and in OFFBOARD (PX4) or GUIDED (ArduPilot)."""
    mode = str(getattr(truth.mode, "name", truth.mode)).upper()
    return bool(truth.armed) and any(m in mode for m in _ENGAGED_MODES)


def shape_field(obstacle_shape: Any) -> dict[str, Any] | None:
    """An obstacle's ``shape`` message field (None for a point)."""
    if isinstance(obstacle_shape, PolygonShape):
        return {"type": "polygon", "vertices": [list(v) for v in obstacle_shape.vertices]}
    if obstacle_shape.radius > 0.0:
        return {"type": "sphere", "radius": float(obstacle_shape.radius)}
    return None


class WorldTrack:
    """One published track: its key, id, role, motion and message shape."""

    __slots__ = ("key", "motion", "role", "shape", "track_id")

    def __init__(self, key: str, track_id: str, role: str, motion: Motion,
                 shape: dict[str, Any] | None) -> None:
        self.key, self.track_id, self.role, self.motion, self.shape = (
            key, track_id, role, motion, shape)


def make_tracks(prefix: str, plans: Sequence[VehiclePlan],
                scenario: Scenario) -> list[WorldTrack]:
    """Each vehicle's goal track, then every obstacle's, on their keys under ``prefix``."""
    tracks = [WorldTrack(key_goal(prefix, p.name), "goal", "goal", p.goal, None)
              for p in plans]
    tracks += [WorldTrack(key_obstacle(prefix, o.id), o.id, "obstacle", o.motion,
                          shape_field(o.shape)) for o in scenario.obstacles]
    return tracks


def track_payload(ms: TrackSample, shape: dict[str, Any] | None, geo: GeoFrame | None,
                  altitude_ref: str) -> bytes:
    """One measured sample's message: v1 in local NED, or (``geo`` given) v2 in WGS84
    around the autopilot's home."""
    if geo is not None:
        obj = global_track(ms, shape, geo, altitude_ref)
        return json.dumps(obj, separators=(",", ":")).encode()
    return encode_track(
        ms.track_id, ms.role, [float(x) for x in ms.pos_ned_m],
        velocity=None if ms.vel_ned_m_s is None else [float(x) for x in ms.vel_ned_m_s],
        stamp=ms.stamp_s, position_std=ms.position_std_m,
        velocity_std=ms.velocity_std_m_s, shape=shape)


def held(k: Kinematics) -> Kinematics:
    """``k``'s position at rest (zero velocity and acceleration)."""
    z = np.zeros_like(k.pos)
    return Kinematics(k.pos, z, z.copy())


def make_sensor(settings: WorldConfig, ndim: int, seed: int) -> TrackSensor:
    """The track sensor of the ``[world]`` table (its rate, noise, dropout, latency)."""
    return TrackSensor(
        SensorSettings(rate_hz=settings.track_rate_hz,
                       position_std_m=settings.position_std_m,
                       velocity_std_m_s=settings.velocity_std_m_s,
                       dropout_probability=settings.dropout_probability,
                       latency_s=settings.latency_ms / 1000.0,
                       publish_velocity=settings.publish_velocity),
        ndim, seed, settings.plane_z_ned_m)


def true_kinematics(tracks: Sequence[WorldTrack], k: int, k0: int | None, rate_hz: float,
                    duration_s: float, *, before_start: bool,
                    after_end: str | None) -> list[Kinematics] | None:
    """The tracks' true kinematics at sensor sample ``k`` (t = 0 at sample ``k0``; None:
    not started), or None for no sample: before the start (unless ``before_start``: held
    at t = 0), before ``k0``, or past ``duration_s`` with ``after_end`` None; past it,
    ``"loop"`` repeats the motions and anything else holds their final state."""
    if k0 is None:
        return [held(tr.motion.at(0.0)) for tr in tracks] if before_start else None
    if k < k0:
        return None
    t_s = (k - k0) / rate_hz
    if t_s <= duration_s:
        return [tr.motion.at(t_s) for tr in tracks]
    if after_end is None:
        return None
    if after_end == "loop":
        return [tr.motion.at(t_s % duration_s) for tr in tracks]
    return [held(tr.motion.at(duration_s)) for tr in tracks]
