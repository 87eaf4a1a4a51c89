"""The daemon's real tick, offline: a simulated world and vehicle on a manual clock.

:class:`Chain` runs :class:`apf_mav.companion.service.Companion` itself (its ``run``
loop, :class:`~apf_mav.companion.tick.Tick`, reporter and recorder unchanged) with

- the scenario's tracks from :class:`~apf_mav.sim.world_source.SimulatedWorldSource`
  (noise, dropout and latency of the SITL world's sensor model),
- any vehicle link implementing the link Protocol, built on the chain's clock (a
  simulated vehicle such as ``sitl.simlink.SimulatedVehicleLink``); one that is
  :class:`Advancing` is stepped by each tick's ``dt`` before the tick,
- a :class:`~apf_mav.companion.clock.ManualClock` advanced tick by tick by a
  :class:`~apf_mav.companion.loop.SteppedScheduler`: nothing waits, so it runs as fast
  as the CPU allows and the same seed gives the same setpoints.

The scenario clock starts when the companion is ENGAGED (as in ``apf-mav demo``) or at
once; at ``duration_s`` of scenario time the chain asks the companion to stop, which
brakes and hands over exactly as online. Hooks (:meth:`Chain.every_tick`) see the chain
before every tick: to send operator commands, cut the telemetry, record the truth.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

from apf_mav.companion.clock import ManualClock
from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.engagement import State
from apf_mav.companion.loop import SteppedScheduler
from apf_mav.companion.record import MemoryRecorder, TickRecord
from apf_mav.companion.reporter import Collect
from apf_mav.companion.service import Companion, Parts
from apf_mav.io.mavlink import VehicleLink
from apf_mav.scenario import Scenario
from apf_mav.sim.world_source import SimulatedWorldSource
from sitl.autopilot_config import HomeConfig
from sitl.sensor import SensorSettings


@runtime_checkable
class Advancing(Protocol):
    """A simulated part stepped by the chain: ``advance(dt_s)`` after the chain's clock
    moved by ``dt_s`` (it reads that clock; it does not move it)."""

    def advance(self, dt_s: float) -> None: ...


@dataclass
class ChainResult:
    """One offline run: every tick's record, the status messages, the exit code, the
    simulated seconds, and the wall-clock and CPU seconds the run took (``speedup``:
    simulated over wall seconds; ``cpu_speedup``: over the process's CPU seconds, what the
    run achieves on a core of its own)."""

    records: list[TickRecord]
    statuses: list[dict[str, Any]]
    exit_code: int
    sim_s: float
    wall_s: float
    cpu_s: float = 0.0
    scenario_t0_s: float | None = None
    fleet: list[bytes] = field(default_factory=list)

    @property
    def speedup(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")

    @property
    def cpu_speedup(self) -> float:
        return self.sim_s / self.cpu_s if self.cpu_s > 0 else float("inf")


class Chain:
    """The companion with a simulated world and vehicle (see the module docstring).

    Parameters
    ----------
    cfg : CompanionConfig
        The companion's config, as ``apf-mav run`` would read it (its Zenoh and MAVLink
        sections are not used: nothing is opened).
    scenario : Scenario
    make_link : callable
        Builds the vehicle link on the chain's clock.
    sensor, seed : the world's sensor model and seed.
    start_on : ``"engaged"`` (the scenario clock starts when the companion is ENGAGED)
        or ``"immediate"``.
    duration_s : scenario seconds before the stop request (default the scenario's).
    max_s : simulated seconds after which the chain stops whatever happened.
    global_home : the world publishes WGS84 global tracks around this home (the
        simulated autopilot's ``[autopilot.home]``); None: local NED tracks.
    """

    def __init__(self, cfg: CompanionConfig, scenario: Scenario,
                 make_link: Callable[[ManualClock], VehicleLink], *,
                 sensor: SensorSettings | None = None, seed: int = 0,
                 start_on: Literal["engaged", "immediate"] = "engaged",
                 duration_s: float | None = None, max_s: float = 600.0,
                 global_home: HomeConfig | None = None) -> None:
        self.cfg = cfg
        self.clock = ManualClock()
        self.world = SimulatedWorldSource(scenario, self.clock, vehicles=(cfg.vehicle.name,),
                                          sensor=sensor, seed=seed, prefix=cfg.zenoh.prefix,
                                          global_home=global_home)
        self.link = make_link(self.clock)
        self.status_out, self.fleet_out = Collect(), Collect()
        self.recorder = MemoryRecorder()
        self.scheduler = SteppedScheduler(cfg.loop.rate_hz, self.clock, self._advanced)
        self.companion = Companion(
            cfg, clock=self.clock, parts=Parts(self.world, self.link, self.status_out,
                                               self.fleet_out),
            scheduler=self.scheduler, recorder=self.recorder)
        self.start_on = start_on
        self.duration_s = scenario.spec.duration_s if duration_s is None else duration_s
        self.max_s = max_s
        self._hooks: list[Callable[[Chain], None]] = []
        if start_on == "immediate":
            self.world.start()

    def every_tick(self, hook: Callable[[Chain], None]) -> None:
        """Call ``hook(chain)`` before every tick (after the clock moved)."""
        self._hooks.append(hook)

    def stop(self) -> None:
        """Ask the companion to stop (it brakes and hands over first, as online)."""
        self.companion.request_stop()

    def _advanced(self, dt_s: float) -> None:
        if isinstance(self.link, Advancing):
            self.link.advance(dt_s)
        if not self.world.started and self.companion.state == State.ENGAGED:
            self.world.start()
        t = self.world.scenario_time_s()
        if (t is not None and t >= self.duration_s) or self.clock.elapsed_s >= self.max_s:
            self.companion.request_stop()
        for hook in self._hooks:
            hook(self)

    def run(self) -> ChainResult:
        """Run to the end (the companion's own ``run``); the records and statuses."""
        wall0, cpu0 = time.perf_counter(), time.process_time()
        sim0 = self.clock.elapsed_s
        with self.companion:
            code = self.companion.run()
        return ChainResult(
            records=self.recorder.records,
            statuses=[json.loads(p) for p in self.status_out.payloads], exit_code=code,
            sim_s=self.clock.elapsed_s - sim0, wall_s=time.perf_counter() - wall0,
            cpu_s=time.process_time() - cpu0, scenario_t0_s=self.world.t0_mono_s,
            fleet=self.fleet_out.payloads)
