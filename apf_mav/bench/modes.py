"""The benchmark's two modes: the same scenarios, flown two ways, scored the same way.

- :attr:`Mode.EXACT`: the planner sees the obstacles' and the goal's true states and the
  robot is the paper's kinematic point (``q += v_cmd dt``): the offline runner,
  :func:`apf_mav.sim.runner.run_scenario`.
- :attr:`Mode.CHAIN`: the daemon's own path, offline and faster than real time: the
  world's noisy, dropped-out tracks -> the track table's Kalman estimates -> planner (and
  filter) -> a simulated vehicle with the mock autopilot's velocity response and limits ->
  the next true state (:mod:`apf_mav.bench.chain_mode`, on ``apf_mav.sim.chain``). It
  needs the simulated vehicle link ``sitl.simlink.SimulatedVehicleLink``; until that is
  there the mode reports itself not available, with the reason. It does not fly chasers
  (``supports``).

A mode is a :class:`ModeRunner`: ``status()`` (available or why not), ``supports(scenario)``
and ``run(scenario, seed)`` returning an :class:`apf_mav.outcome.Outcome`, so both modes
give the very same per-run metrics. :func:`runner_for` picks the runner for a :class:`Mode`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

from apf_mav.outcome import Outcome, summarize
from apf_mav.scenario import Scenario


class Mode(enum.Enum):
    """How a scenario is flown."""

    EXACT = "exact"
    CHAIN = "chain"


@dataclass(frozen=True, slots=True)
class ModeStatus:
    """Whether a mode can run here, and a line saying what it runs (or why not)."""

    available: bool
    detail: str


class ModeRunner(Protocol):
    """One way of flying a scenario; every mode returns the same :class:`Outcome`."""

    mode: Mode

    def status(self) -> ModeStatus: ...

    def supports(self, scenario: Scenario) -> bool: ...

    def run(self, scenario: Scenario, seed: int) -> Outcome: ...


class ExactRunner:
    """Exact obstacle states, kinematic robot: the offline runner."""

    mode = Mode.EXACT

    def status(self) -> ModeStatus:
        return ModeStatus(True, "exact obstacle and goal states; kinematic robot "
                                "(q += v_cmd dt); apf_mav.sim.runner")

    def supports(self, scenario: Scenario) -> bool:
        return True

    def run(self, scenario: Scenario, seed: int) -> Outcome:
        from apf_mav.sim.runner import run_scenario, trajectory_of

        spec = scenario.spec
        return summarize(trajectory_of(run_scenario(scenario)), spec.capture_radius_m,
                         spec.capture_speed_m_s)


class ChainRunner:
    """The daemon's real tick offline: tracks -> Kalman -> planner -> simulated vehicle."""

    mode = Mode.CHAIN

    def status(self) -> ModeStatus:
        try:
            from apf_mav.bench.chain_mode import CHAIN_SENSOR, default_link_factory
        except ImportError as exc:
            return ModeStatus(False, f"not available: apf_mav.sim.chain is missing ({exc})")
        factory, what = default_link_factory()
        if factory is None:
            return ModeStatus(False, f"not available: {what}")
        return ModeStatus(True, "world tracks "
                                f"({CHAIN_SENSOR.position_std_m} m noise, "
                                f"{CHAIN_SENSOR.dropout_probability:.0%} dropout, "
                                f"{CHAIN_SENSOR.latency_s * 1000:.0f} ms) -> TrackTable "
                                f"Kalman estimates -> the companion's tick -> {what}; "
                                "apf_mav.sim.chain")

    def supports(self, scenario: Scenario) -> bool:
        from apf_mav.bench.chain_mode import supports

        return supports(scenario)

    def run(self, scenario: Scenario, seed: int) -> Outcome:
        from apf_mav.bench.chain_mode import run_chain_mode

        return run_chain_mode(scenario, seed)


def runner_for(mode: Mode) -> ModeRunner:
    """The runner of ``mode``."""
    if mode is Mode.EXACT:
        return ExactRunner()
    return ChainRunner()


def parse_modes(text: str) -> tuple[Mode, ...]:
    """``"exact,chain"`` -> the modes, in order; a clear error naming a wrong word."""
    out: list[Mode] = []
    for word in (w.strip() for w in text.split(",")):
        try:
            mode = Mode(word)
        except ValueError:
            raise ValueError(f"unknown bench mode {word!r}; choose from "
                             f"{', '.join(m.value for m in Mode)}") from None
        if mode not in out:
            out.append(mode)
    if not out:
        raise ValueError("no bench mode given")
    return tuple(out)
