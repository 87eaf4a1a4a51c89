"""A simulated world behind the companion's track-source seam (offline, no Zenoh).

:class:`SimulatedWorldSource` implements :class:`apf_mav.companion.sources.TrackSource`
from a scenario the way the SITL world (:mod:`sitl.world`) publishes it: every track (each
vehicle's goal, every obstacle) is sampled on a fixed grid at the sensor rate with the
world's sensor model (:class:`sitl.sensor.TrackSensor`: Gaussian noise, dropout,
latency), encoded as track message v1 on the same keys, stamped with its true measurement
time, and handed over once its latency has passed. Time is the injected clock's, so on a
:class:`~apf_mav.companion.clock.ManualClock` the run is deterministic for a seed.

Before :meth:`start` only the goals are published, at their t = 0 position and without a
velocity (the companion needs a goal to engage on; the start time is not known in
advance, so nothing can be published moving toward its t = 0 state); the obstacles appear
at t = 0 with their true state, as an obstacle entering the sensor's view. (Held still
until the start with a zero velocity, the tracks jumped into motion at t = 0, a velocity
step outside the safety filter's assumptions that the track table's gate rejected:
Mahalanobis d^2 30-500 on the first moving samples.) :meth:`start` puts the scenario's
t = 0 on the next grid sample. Operator commands are queued with :meth:`command`;
:meth:`drop_track` stops a track (a perception source that died).
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import math
from collections.abc import Sequence
from typing import Any

from apf_mav.companion.clock import Clock
from apf_mav.companion.sources import Drained, Received
from apf_mav.io.encode import track_object
from apf_mav.io.zenoh_io import key_command, key_goal, key_obstacle
from apf_mav.scenario import Motion, PolygonShape, Scenario
from sitl.autopilot_config import HomeConfig
from sitl.geo import global_track, home_frame
from sitl.sensor import SensorSettings, TrackSample, TrackSensor
from sitl.world import plan_vehicles


def shape_field(shape: Any) -> dict[str, Any] | None:
    """A scenario obstacle's shape as the track message's ``shape`` (None: a point)."""
    if isinstance(shape, PolygonShape):
        return {"type": "polygon", "vertices": [list(v) for v in shape.vertices]}
    if shape.radius > 0.0:
        return {"type": "sphere", "radius": float(shape.radius)}
    return None


class SimulatedWorldSource:
    """Track samples of a scenario on an injected clock (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
    clock : Clock
        Read at creation (the sensor grid's origin) and at every drain.
    vehicles : names whose goals are published (``[[sitl.vehicles]]`` or one robot).
    sensor : the sensor model (rate, noise, dropout, latency).
    seed : sensor seed; the same seed gives the same messages.
    prefix : the Zenoh key prefix the keys are built with.
    plane_z_ned_m : z (down) of a 2-D scenario's plane.
    command_vehicle : whose command key :meth:`command` samples arrive on.
    global_home : publish WGS84 global tracks (message v2) around this home (the
        simulated autopilot's ``[autopilot.home]``) with ``altitude_ref``; None: local NED.
    """

    def __init__(self, scenario: Scenario, clock: Clock, *, vehicles: Sequence[str] = ("uav1",),
                 sensor: SensorSettings | None = None, seed: int = 0, prefix: str = "apf",
                 plane_z_ned_m: float = 0.0, command_vehicle: str | None = None,
                 global_home: HomeConfig | None = None, altitude_ref: str = "amsl") -> None:
        self._geo = None if global_home is None else home_frame(global_home)
        self._altitude_ref = altitude_ref
        self.scenario = scenario
        self.clock = clock
        self.plans = plan_vehicles(scenario, list(vehicles))
        self.sensor = TrackSensor(sensor or SensorSettings(), scenario.ndim, seed, plane_z_ned_m)
        self._rate = self.sensor.settings.rate_hz
        self.tracks: list[tuple[str, str, str, Motion, dict[str, Any] | None]] = [
            (key_goal(prefix, p.name), "goal", "goal", p.goal, None) for p in self.plans]
        self.tracks += [(key_obstacle(prefix, o.id), o.id, "obstacle", o.motion,
                         shape_field(o.shape)) for o in scenario.obstacles]
        self._shapes = {key: shape for key, _, _, _, shape in self.tracks}
        self._command_key = key_command(prefix, command_vehicle or self.plans[0].name)
        self._mono0, self._wall0 = clock.monotonic(), clock.wall()
        self._k = 0
        self._k0: int | None = None
        self._pending: list[tuple[float, int, TrackSample]] = []
        self._seq = 0
        self._commands: list[Received] = []
        self.published = 0

    @property
    def started(self) -> bool:
        return self._k0 is not None

    @property
    def t0_mono_s(self) -> float | None:
        """Monotonic time of the scenario's t = 0 (None before :meth:`start`)."""
        return None if self._k0 is None else self._grid(self._k0)

    def scenario_time_s(self) -> float | None:
        t0 = self.t0_mono_s
        return None if t0 is None else self.clock.monotonic() - t0

    def start(self) -> None:
        """Start the scenario clock at the next sensor sample (idempotent)."""
        if self._k0 is None:
            now = self.clock.monotonic()
            self._k0 = max(self._k, math.ceil((now - self._mono0) * self._rate - 1e-9))
            self.sensor.reset()  # the run's noise depends on the seed only

    def drop_track(self, key: str) -> None:
        """Stop sampling the track on ``key`` from now on (its publisher died); samples
        already taken still arrive after their latency."""
        self.tracks = [tr for tr in self.tracks if tr[0] != key]

    def command(self, payload: bytes) -> None:
        """An operator command arriving on the vehicle's command key now."""
        self._commands.append((self._command_key, payload, self.clock.wall()))

    def drain(self) -> Drained:
        now = self.clock.monotonic()
        self._sample_until(now)
        out: list[Received] = []
        wall = self.clock.wall()
        while self._pending and self._pending[0][0] <= now + 1e-9:
            _, _, ms = heapq.heappop(self._pending)
            out.append((ms.key, self._encode(ms), wall))
        self.published += len(out)
        commands, self._commands = tuple(self._commands), []
        return Drained(tuple(out), commands)

    def close(self) -> None:
        self._pending.clear()

    def _grid(self, k: int) -> float:
        return self._mono0 + k / self._rate

    def _sample_until(self, now: float) -> None:
        latency = self.sensor.settings.latency_s
        while self._grid(self._k) <= now + 1e-9:
            k = self._k
            self._k += 1
            k0 = self._k0
            before = k0 is None
            if k0 is None:
                kin = [motion.at(0.0) for _, _, _, motion, _ in self.tracks]
            elif k >= k0:
                t_s = (k - k0) / self._rate
                kin = [motion.at(t_s) for _, _, _, motion, _ in self.tracks]
            else:
                continue
            stamp = self._wall0 + k / self._rate
            for (key, track_id, role, _, _), kn in zip(self.tracks, kin, strict=True):
                if before and role != "goal":
                    continue
                ms = self.sensor.measure(key, track_id, role, kn, stamp)
                if ms is not None and before:  # where it will start, not yet how it moves
                    ms = dataclasses.replace(ms, vel_ned_m_s=None, velocity_std_m_s=None)
                if ms is not None:
                    heapq.heappush(self._pending, (self._grid(k) + latency, self._seq, ms))
                    self._seq += 1

    def _encode(self, ms: TrackSample) -> bytes:
        if self._geo is not None:
            obj = global_track(ms, self._shapes[ms.key], self._geo, self._altitude_ref)
            return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        # the v1 object as encode_track builds it; checked once, where the tick decodes it
        obj = track_object(
            ms.track_id, ms.role, ms.pos_ned_m, velocity=ms.vel_ned_m_s, stamp=ms.stamp_s,
            position_std=ms.position_std_m, velocity_std=ms.velocity_std_m_s,
            shape=self._shapes[ms.key])
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
