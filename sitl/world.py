"""The world simulator: a scenario's goal and obstacles, published as noisy Zenoh tracks.

:class:`World` runs on its own thread, in real time:

- **Sensor** (``[world] track_rate_hz``): every track (each vehicle's goal, every
  obstacle) is sampled on a fixed grid, with noise, dropout and latency
  (:mod:`sitl.sensor`), encoded as track message v1 (``apf_mav.io.codec.encode_track``)
  and put on its key (``shared/DESIGN.md``): goal on ``<prefix>/<vehicle>/goal`` (id
  ``goal``), obstacle ``<id>`` on ``<prefix>/world/obstacles/<id>`` (its shape in the
  message). ``stamp`` is the true measurement time (UNIX epoch s, the wall clock read at
  the sample, so a wall-clock step moves the stamps with it); the message leaves
  ``latency_ms`` later. The motion's time base is the sample grid (``k / rate``).
- **Monitor** (``[world] rate_hz``): reads each vehicle's truth from its mock autopilot
  (``truth()``), evaluates clearance, collisions and capture (:mod:`sitl.monitor`), keeps
  one trajectory row per step.
- **Status** (``status_rate_hz``, default 1 Hz): JSON on ``<prefix>/world/status``.

Frames. The scenario's coordinates *are* the vehicle's local NED (metres, origin = the
autopilot's home): each vehicle's autopilot is started at its scenario start position
(``initial_position_ned``, :func:`initial_position_ned`), so world and vehicle share the
origin. A 2-D scenario's (x, y) are (north, east); its tracks get z = ``plane_z_ned_m``
and the monitor compares horizontal positions and velocities only, whatever altitude a
multicopter flies at. A vehicle starts on the ground: z = 0 in 2-D, the scenario's z in 3-D.

Start. The scenario clock's t = 0 comes per ``start_on``: ``immediate`` (at
:meth:`World.start`), ``armed`` (every vehicle armed and in OFFBOARD/GUIDED) or ``key``
(a sample on ``<prefix>/world/start``, or :meth:`World.trigger_start`); then
``start_delay_s``. t = 0 is put on the sensor grid, so a seed gives the same messages.
Before t = 0 the tracks are held at their t = 0 positions, zero velocity.

End. At ``duration_s`` of scenario time the referee's run is complete (``done`` is set).
With ``[world] duration_s`` given (a bound) or ``after_end = "stop"`` the thread then
finishes (``ended`` is set); otherwise, like a SITL that runs until stopped, it goes on
publishing the tracks held at their final state (``after_end = "hold"``, zero velocity)
or looping the scenario's motions (``"loop"``) until :meth:`World.stop`. :meth:`World.stop`
(also on leaving the ``with`` block) joins it, undeclares everything and writes
``summary.json`` (and closes ``trajectory.csv``, whose rows are written as the monitor
makes them, so a long run keeps no trajectory in memory) into ``out_dir``.
"""

from __future__ import annotations

import csv
import heapq
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from apf_mav.io.codec import encode_track
from apf_mav.io.zenoh_io import TrackPublisher, key_goal, key_obstacle
from apf_mav.scenario import Kinematics, Motion, PolygonShape, Scenario
from sitl.autopilot_config import HomeConfig
from sitl.config import MonitorConfig, ScenarioSitlExtras, WorldConfig
from sitl.geo import global_track, home_frame
from sitl.monitor import Monitor, TruthSample, VehiclePlan
from sitl.sensor import SensorSettings, TrackSample, TrackSensor

log = logging.getLogger(__name__)

_ENGAGED_MODES = ("OFFBOARD", "GUIDED")
_MAX_CATCH_UP_S = 1.0  # a sensor falling further behind skips ahead instead of bursting
_WALL_TOLERANCE_S = 1e-3  # the stamps' epoch follows the wall clock within this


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


def _shape_field(obstacle_shape: Any) -> dict[str, Any] | None:
    if isinstance(obstacle_shape, PolygonShape):
        return {"type": "polygon", "vertices": [list(v) for v in obstacle_shape.vertices]}
    if obstacle_shape.radius > 0.0:
        return {"type": "sphere", "radius": float(obstacle_shape.radius)}
    return None


class _Track:
    """One published track: its key, id, role, motion and message shape."""

    __slots__ = ("key", "motion", "role", "shape", "track_id")

    def __init__(self, key: str, track_id: str, role: str, motion: Motion,
                 shape: dict[str, Any] | None) -> None:
        self.key, self.track_id, self.role, self.motion, self.shape = (
            key, track_id, role, motion, shape)


class World:
    """The world simulator (see the module docstring).

    Parameters
    ----------
    scenario : the loaded scenario.
    zenoh_session : an open ``zenoh.Session``; the world declares its publishers (and,
        for ``start_on = "key"``, a subscriber) on it and undeclares them on stop. The
        caller owns and closes the session.
    vehicle_truth : one vehicle's ``truth`` callable (named ``settings.vehicle``) or a
        mapping vehicle name -> ``truth`` callable (several vehicles). Called from the
        world's thread at ``rate_hz``; must be thread-safe (the mock autopilot's is).
    settings : the ``[world]`` table.
    seed : the sensor seed; None = ``settings.seed``.
    monitor : the ``[monitor]`` table.
    home : the autopilots' home (``[autopilot.home]``: their local origin at boot), around
        which ``frame = "global"`` tracks are published; default :class:`HomeConfig`'s.
    """

    def __init__(self, scenario: Scenario, zenoh_session: Any,
                 vehicle_truth: TruthSource | Mapping[str, TruthSource],
                 settings: WorldConfig, seed: int | None = None, *,
                 monitor: MonitorConfig | None = None, home: HomeConfig | None = None) -> None:
        self.scenario = scenario
        self._geo = home_frame(home or HomeConfig()) if settings.frame == "global" else None
        self.settings = settings
        self.monitor_settings = monitor or MonitorConfig()
        self._session = zenoh_session
        self._truths: dict[str, TruthSource] = (
            dict(vehicle_truth) if isinstance(vehicle_truth, Mapping)
            else {settings.vehicle: vehicle_truth})
        self.plans = plan_vehicles(scenario, list(self._truths),
                                   self.monitor_settings.robot_radius_m)
        self.seed = settings.seed if seed is None else int(seed)
        self.duration_s = settings.duration_s or scenario.spec.duration_s
        self.prefix = settings.zenoh.prefix
        self.sensor = TrackSensor(
            SensorSettings(rate_hz=settings.track_rate_hz,
                           position_std_m=settings.position_std_m,
                           velocity_std_m_s=settings.velocity_std_m_s,
                           dropout_probability=settings.dropout_probability,
                           latency_s=settings.latency_ms / 1000.0,
                           publish_velocity=settings.publish_velocity),
            scenario.ndim, self.seed, settings.plane_z_ned_m)
        self.monitor = Monitor(scenario, self.plans,
                               vehicle_clearance=self.monitor_settings.vehicle_clearance,
                               record_rows=self.monitor_settings.trajectory)
        self.tracks = self._make_tracks()
        self._shapes = {tr.key: tr.shape for tr in self.tracks}
        self.status_key = f"{self.prefix}/world/status"
        self.start_key = f"{self.prefix}/world/start"
        self.published = 0
        self.done = threading.Event()   # the referee's run is complete
        self.ended = threading.Event()  # the world's thread has finished
        self._keep_publishing = (settings.duration_s is None
                                 and settings.after_end in ("hold", "loop"))
        self._trajectory_files: dict[str, Any] = {}
        self.started = threading.Event()
        self._stop = threading.Event()
        self._trigger = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._publishers: dict[str, Any] = {}
        self._start_sub: Any = None
        self._pending: list[tuple[float, int, TrackSample]] = []
        self._seq = 0
        self._status: dict[str, Any] = {"state": "idle"}
        self._summary: dict[str, Any] | None = None
        self._error: BaseException | None = None
        self._mono0 = self._epoch0 = 0.0
        self._k = 0                       # next sensor sample index on the grid
        self._k0: int | None = None       # grid index of t = 0
        self._next_monitor = self._next_status = math.inf
        self._trigger_mono: float | None = None
        self._last_t_s = 0.0
        self._finished = False

    # ---------------------------------------------------------------- lifecycle

    def _make_tracks(self) -> list[_Track]:
        tracks = [_Track(key_goal(self.prefix, p.name), "goal", "goal", p.goal, None)
                  for p in self.plans]
        tracks += [_Track(key_obstacle(self.prefix, o.id), o.id, "obstacle", o.motion,
                          _shape_field(o.shape)) for o in self.scenario.obstacles]
        return tracks

    def start(self) -> World:
        """Declare the publishers and start the world's thread (idempotent)."""
        if self._thread is not None:
            return self
        for tr in self.tracks:
            self._publishers[tr.key] = TrackPublisher(self._session, tr.key)
        if self.settings.status_rate_hz > 0.0:
            self._publishers[self.status_key] = TrackPublisher(self._session, self.status_key)
        if self.settings.start_on == "key":
            # Only sets an event: never block inside a Zenoh callback.
            self._start_sub = self._session.declare_subscriber(
                self.start_key, lambda _sample: self._trigger.set())
        self._mono0, self._epoch0 = time.monotonic(), time.time()
        self._next_status = self._mono0 if self.settings.status_rate_hz > 0.0 else math.inf
        log.info("world: scenario %s, %d vehicle(s) %s, %d obstacle(s), tracks at %.1f Hz, "
                 "start on %s", self.scenario.name, len(self.plans),
                 [p.name for p in self.plans], len(self.scenario.obstacles),
                 self.settings.track_rate_hz, self.settings.start_on)
        self._thread = threading.Thread(target=self._run, name="sitl-world", daemon=True)
        self._thread.start()
        return self

    def trigger_start(self) -> None:
        """Start the scenario clock now (for ``start_on = "key"``; harmless otherwise)."""
        self._trigger.set()

    def stop(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """Stop the thread (bounded by ``timeout_s``), undeclare, write the results.

        Returns the summary (also written to ``out_dir/summary.json``). Idempotent.
        """
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("world thread did not stop within %.1f s", timeout_s)
        for pub in self._publishers.values():
            pub.close()
        self._publishers.clear()
        if self._start_sub is not None:
            _undeclare(self._start_sub)
            self._start_sub = None
        if self._summary is None:
            self._summary = self.summary()
            self._write_outputs(self._summary)
        return self._summary

    def __enter__(self) -> World:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def error(self) -> BaseException | None:
        """The exception that ended the world's thread, if any."""
        return self._error

    @property
    def t0_epoch_s(self) -> float | None:
        """UNIX time of the scenario's t = 0 (None before the start)."""
        if self._k0 is None:
            return None
        return self._epoch0 + self._k0 / self.settings.track_rate_hz

    def status(self) -> dict[str, Any]:
        """A snapshot of the world's progress (what it publishes on the status key)."""
        with self._lock:
            return json.loads(json.dumps(self._status))

    # ---------------------------------------------------------------- the thread

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                self._check_start(now)
                self._sample_due(now)
                self._monitor_due(now)
                self._publish_due(now)
                self._status_due(now)
                if self._finished and not self._pending:
                    self._complete()
                    if not self._keep_publishing:
                        break  # the run is over and every sample taken has been published
                wake = min(self._grid_mono(self._k), self._next_monitor, self._next_status,
                           self._pending[0][0] if self._pending else math.inf)
                self._stop.wait(max(0.0, min(wake - time.monotonic(), 0.5)))
        except Exception as exc:  # the thread must report, not vanish
            log.exception("world thread failed")
            self._error = exc
        finally:
            self._finished = True
            self._publish_status(time.monotonic())
            self.done.set()
            self.ended.set()

    def _complete(self) -> None:
        if not self.done.is_set():
            self._publish_status(time.monotonic())
            self.done.set()
            if self._keep_publishing:
                log.info("world: scenario complete; %s its tracks until stopped",
                         "holding" if self.settings.after_end == "hold" else "looping")

    def _grid_mono(self, k: int) -> float:
        return self._mono0 + k / self.settings.track_rate_hz

    def _check_start(self, now: float) -> None:
        if self._k0 is not None:
            return
        s = self.settings
        if self._trigger_mono is None:
            cond = (s.start_on == "immediate" or self._trigger.is_set()
                    or (s.start_on == "armed"
                        and all(is_engaged(f()) for f in self._truths.values())))
            if cond:
                self._trigger_mono = now
                log.info("world: start condition (%s) met", s.start_on)
            elif s.start_timeout_s is not None and now - self._mono0 > s.start_timeout_s:
                log.error("world: start condition (%s) not met within %.1f s, ending",
                          s.start_on, s.start_timeout_s)
                self._finished = True
                self._keep_publishing = False
                return
        if self._trigger_mono is not None and now >= self._trigger_mono + s.start_delay_s:
            # t = 0 on the sensor grid: the next sample is the scenario's first.
            self._k0 = max(self._k, math.ceil((now - self._mono0) * s.track_rate_hz - 1e-9))
            t0 = self._grid_mono(self._k0)
            self._next_monitor = t0
            self.sensor.reset()  # the run's noise depends on the seed only
            self.started.set()
            log.info("world: scenario clock started, duration %.1f s", self.duration_s)

    def _sample_due(self, now: float) -> None:
        if self._finished and not self._keep_publishing:
            self._k = max(self._k, math.ceil((now - self._mono0) * self.settings.track_rate_hz))
            return
        rate = self.settings.track_rate_hz
        behind = now - self._grid_mono(self._k)
        if behind > _MAX_CATCH_UP_S:
            skip = int(behind * rate)
            log.warning("world: sensor %.2f s behind, skipping %d samples", behind, skip)
            self._k += skip
        self._follow_wall_clock()
        while self._grid_mono(self._k) <= now:
            k = self._k
            self._k += 1
            if self._k0 is None:
                if not self.settings.publish_before_start:
                    continue
                kin = [_held(tr.motion.at(0.0)) for tr in self.tracks]
            elif k >= self._k0:
                t_s = (k - self._k0) / rate
                if t_s > self.duration_s:
                    if not self._keep_publishing:
                        continue
                    kin = self._after_end(t_s)
                else:
                    kin = [tr.motion.at(t_s) for tr in self.tracks]
            else:
                continue
            stamp = self._epoch0 + k / rate
            for tr, kn in zip(self.tracks, kin, strict=True):
                ms = self.sensor.measure(tr.key, tr.track_id, tr.role, kn, stamp)
                if ms is not None:
                    due = self._grid_mono(k) + self.sensor.settings.latency_s
                    heapq.heappush(self._pending, (due, self._seq, ms))
                    self._seq += 1

    def _after_end(self, t_s: float) -> list[Kinematics]:
        if self.settings.after_end == "loop":
            return [tr.motion.at(t_s % self.duration_s) for tr in self.tracks]
        return [_held(tr.motion.at(self.duration_s)) for tr in self.tracks]

    def _follow_wall_clock(self) -> None:
        """The wall clock read at the sample: when it has moved from the grid's epoch by
        more than :data:`_WALL_TOLERANCE_S` (a step by NTP or an operator, or slewing
        adding up), the epoch is re-based to it, so the stamps follow the machine's clock
        as every other process's do (a fixed start epoch made every track look stale after
        a 3 s step). Between re-bases the stamps stay exactly on the ``k / rate`` grid,
        which stays the motion's time base."""
        epoch = time.time() - time.monotonic() + self._mono0
        step = epoch - self._epoch0
        if abs(step) > _WALL_TOLERANCE_S:
            if abs(step) > 0.25:
                log.warning("world: wall clock stepped by %+.3f s; stamps follow it", step)
            self._epoch0 = epoch

    def _publish_due(self, now: float) -> None:
        while self._pending and self._pending[0][0] <= now:
            _, _, ms = heapq.heappop(self._pending)
            tr_shape = self._shapes[ms.key]
            if self._geo is not None:  # WGS84 around the autopilot's home (message v2)
                obj = global_track(ms, tr_shape, self._geo, self.settings.altitude_ref)
                self._publishers[ms.key].put(json.dumps(obj, separators=(",", ":")).encode())
                self.published += 1
                continue
            payload = encode_track(
                ms.track_id, ms.role, [float(x) for x in ms.pos_ned_m],
                velocity=None if ms.vel_ned_m_s is None else [float(x) for x in ms.vel_ned_m_s],
                stamp=ms.stamp_s, position_std=ms.position_std_m,
                velocity_std=ms.velocity_std_m_s, shape=tr_shape)
            self._publishers[ms.key].put(payload)
            self.published += 1

    def _monitor_due(self, now: float) -> None:
        if self._k0 is None or now < self._next_monitor:
            return
        t0 = self._grid_mono(self._k0)
        t_s = now - t0
        truths = {name: truth_sample(f()) for name, f in self._truths.items()}
        steps = self.monitor.step(t_s, truths)
        self._flush_trajectory()
        self._last_t_s = t_s
        period = 1.0 / self.settings.rate_hz
        self._next_monitor = max(self._next_monitor + period, now + 0.2 * period)
        with self._lock:
            self._status = self._status_dict("running", t_s, steps)
        if t_s >= self.duration_s:
            log.info("world: scenario time %.2f s reached, run complete", t_s)
            self._finished = True
            self._next_monitor = math.inf

    def _status_dict(self, state: str, t_s: float, steps: Mapping[str, Any]) -> dict[str, Any]:
        vehicles = {}
        for name, st in steps.items():
            vehicles[name] = {
                "position_error_m": round(st.position_error_m, 4),
                "velocity_error_m_s": round(st.velocity_error_m_s, 4),
                "min_clearance_m": _json_float(st.min_clearance_m),
                "captured_now": st.captured_now,
            }
        summary = self.monitor.summary(self.planner_label, t_s)
        return {"state": state, "scenario": self.scenario.name, "t_s": round(t_s, 3),
                "duration_s": self.duration_s, "collisions": summary["collisions"],
                "min_clearance_m": summary["min_clearance_m"],
                "captured": summary["captured"], "vehicles": vehicles,
                "published": self.published, "dropped": self.sensor.dropped}

    def _status_due(self, now: float) -> None:
        if now < self._next_status:
            return
        rate = self.settings.status_rate_hz
        self._next_status = now + 1.0 / rate if rate > 0.0 else math.inf
        self._publish_status(now)

    def _publish_status(self, now: float) -> None:
        pub = self._publishers.get(self.status_key)
        with self._lock:
            if self._k0 is None:
                self._status = {"state": "waiting", "scenario": self.scenario.name,
                                "start_on": self.settings.start_on,
                                "published": self.published}
            elif self._finished:
                self._status = {**self._status, "state": "done"}
            msg = json.dumps(self._status)
        if pub is not None:
            try:
                pub.put(msg.encode("utf-8"))
            except Exception as exc:  # a closing session must not kill the final status
                log.debug("status not published: %s", exc)

    # ---------------------------------------------------------------- results

    @property
    def planner_label(self) -> str:
        if self.monitor_settings.planner:
            return self.monitor_settings.planner
        name = self.scenario.spec.planner.get("model")
        return str(name) if name else "external"

    def summary(self) -> dict[str, Any]:
        """The run's summary so far (``shared/DESIGN.md`` fields)."""
        duration = self._last_t_s if self.monitor.steps else 0.0
        return self.monitor.summary(self.planner_label, duration)

    def _flush_trajectory(self) -> None:
        """Append the monitor's new trajectory rows to the CSV files and drop them from
        memory (a SITL that runs for hours must not keep its trajectory in RAM)."""
        if not self.monitor_settings.trajectory:
            return
        if self.settings.out_dir is None:
            for plan in self.plans:  # nowhere to write: keep nothing
                del self.monitor.trajectory_rows(plan.name)[:]
            return
        if not self._trajectory_files:
            out = Path(self.settings.out_dir)
            out.mkdir(parents=True, exist_ok=True)
            single = len(self.plans) == 1
            for plan in self.plans:
                name = "trajectory.csv" if single else f"trajectory_{plan.name}.csv"
                fh = (out / name).open("w", newline="", encoding="utf-8")
                writer = csv.writer(fh)
                writer.writerow(self.monitor.trajectory_header())
                self._trajectory_files[plan.name] = (fh, writer)
        for plan in self.plans:
            rows = self.monitor.trajectory_rows(plan.name)
            self._trajectory_files[plan.name][1].writerows(rows)
            del rows[:]

    def _write_outputs(self, summary: dict[str, Any]) -> None:
        if self.settings.out_dir is None:
            return
        out = Path(self.settings.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                          encoding="utf-8")
        self._flush_trajectory()
        for fh, _ in self._trajectory_files.values():
            fh.close()
        self._trajectory_files.clear()
        log.info("world: wrote %s", out / "summary.json")


def _held(k: Kinematics) -> Kinematics:
    z = np.zeros_like(k.pos)
    return Kinematics(k.pos, z, z.copy())


def _json_float(x: float) -> float | None:
    return round(float(x), 4) if math.isfinite(x) else None


def _undeclare(obj: Any) -> None:
    try:
        obj.undeclare()
    except Exception as exc:  # a closed session: nothing left to undeclare
        log.debug("undeclare failed: %s", exc)
