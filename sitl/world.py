"""The world simulator: a scenario's goal and obstacles, published as noisy Zenoh tracks.

:class:`World` runs on its own thread, in real time:

- **Sensor** (``[world] track_rate_hz``): every track (each vehicle's goal, every
  obstacle) is sampled on a fixed grid, with noise, dropout and latency
  (:mod:`sitl.sensor`), encoded as track message v1 (``apf_mav.io.encode.encode_track``)
  and put on its key (``shared/DESIGN.md``): goal on ``<prefix>/<vehicle>/goal`` (id
  ``goal``), obstacle ``<id>`` on ``<prefix>/world/obstacles/<id>`` (its shape in the
  message). ``stamp`` is the true measurement time (UNIX epoch s, the wall clock read at
  the sample, so a wall-clock step moves the stamps with it); the message leaves
  ``latency_ms`` later. The motion's time base is the sample grid (``k / rate``).
- **Monitor** (``[world] rate_hz``): reads each vehicle's truth from its mock autopilot
  (``truth()``), evaluates clearance, collisions and capture (:mod:`sitl.monitor`), keeps
  one trajectory row per step.
- **Status** (``status_rate_hz``, default 1 Hz): JSON on ``<prefix>/world/status``.

Frames: the scenario's coordinates are the vehicles' local NED (:mod:`sitl.world_plan`).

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

import heapq
import json
import logging
import math
import threading
import time
from collections.abc import Mapping
from typing import Any

from apf_mav.io.zenoh_io import TrackPublisher
from apf_mav.scenario import Scenario
from sitl.autopilot_config import HomeConfig
from sitl.config import MonitorConfig, WorldConfig
from sitl.geo import home_frame
from sitl.sensor import TrackSample
from sitl.world_plan import (
    TruthSource,
    VehicleTruth,
    WorldTrack,
    initial_position_ned,
    is_engaged,
    make_sensor,
    make_tracks,
    plan_vehicles,
    track_payload,
    true_kinematics,
    truth_sample,
)
from sitl.world_record import WorldRecord

__all__ = ["TruthSource", "VehicleTruth", "World", "initial_position_ned", "is_engaged",
           "plan_vehicles", "truth_sample"]

log = logging.getLogger(__name__)

_MAX_CATCH_UP_S = 1.0  # a sensor falling further behind skips ahead instead of bursting
_WALL_TOLERANCE_S = 1e-3  # the stamps' epoch follows the wall clock within this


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
        self.sensor = make_sensor(settings, scenario.ndim, self.seed)
        self.record = WorldRecord(scenario, self.plans, self.monitor_settings,
                                  settings.out_dir)
        self.monitor = self.record.monitor
        self.tracks: list[WorldTrack] = make_tracks(self.prefix, self.plans, scenario)
        self._shapes = {tr.key: tr.shape for tr in self.tracks}
        self.status_key = f"{self.prefix}/world/status"
        self.start_key = f"{self.prefix}/world/start"
        self.published = 0
        self.done = threading.Event()   # the referee's run is complete
        self.ended = threading.Event()  # the world's thread has finished
        self._keep_publishing = (settings.duration_s is None
                                 and settings.after_end in ("hold", "loop"))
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
            self.record.write_outputs(self._summary)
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
            kin = true_kinematics(
                self.tracks, k, self._k0, rate, self.duration_s,
                before_start=self.settings.publish_before_start,
                after_end=self.settings.after_end if self._keep_publishing else None)
            if kin is None:
                continue
            stamp = self._epoch0 + k / rate
            for tr, kn in zip(self.tracks, kin, strict=True):
                ms = self.sensor.measure(tr.key, tr.track_id, tr.role, kn, stamp)
                if ms is not None:
                    due = self._grid_mono(k) + self.sensor.settings.latency_s
                    heapq.heappush(self._pending, (due, self._seq, ms))
                    self._seq += 1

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
            self._publishers[ms.key].put(track_payload(
                ms, self._shapes[ms.key], self._geo, self.settings.altitude_ref))
            self.published += 1

    def _monitor_due(self, now: float) -> None:
        if self._k0 is None or now < self._next_monitor:
            return
        t0 = self._grid_mono(self._k0)
        t_s = now - t0
        truths = {name: truth_sample(f()) for name, f in self._truths.items()}
        steps = self.record.step(t_s, truths)
        self._last_t_s = t_s
        period = 1.0 / self.settings.rate_hz
        self._next_monitor = max(self._next_monitor + period, now + 0.2 * period)
        with self._lock:
            self._status = self.record.status(t_s, steps, self.duration_s, self.published,
                                              self.sensor.dropped)
        if t_s >= self.duration_s:
            log.info("world: scenario time %.2f s reached, run complete", t_s)
            self._finished = True
            self._next_monitor = math.inf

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
                self._status = self.record.waiting(self.settings.start_on, self.published)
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
        return self.record.planner_label

    def summary(self) -> dict[str, Any]:
        """The run's summary so far (``shared/DESIGN.md`` fields)."""
        return self.record.summary(self._last_t_s if self.monitor.steps else 0.0)


def _undeclare(obj: Any) -> None:
    try:
        obj.undeclare()
    except Exception as exc:  # a closed session: nothing left to undeclare
        log.debug("undeclare failed: %s", exc)
