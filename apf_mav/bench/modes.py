"""The benchmark's two modes: the same scenarios, flown two ways, scored the same way.

- :attr:`Mode.EXACT`: the planner sees the obstacles' and the goal's true states and the
  robot is the paper's kinematic point (``q += v_cmd dt``): the offline runner,
  :func:`apf_mav.sim.runner.run_scenario`.
- :attr:`Mode.CHAIN`: the daemon's own path, offline and faster than real time: the
  world's noisy, dropped-out tracks -> the track table's Kalman estimates -> planner (and
  filter) -> a simulated vehicle with the mock autopilot's velocity response and limits ->
  the next true state. Built by ``apf_mav.sim.chain`` (the tick and sitl helpers' seam);
  the bench calls ``apf_mav.sim.chain.run_chain(scenario, seed=...)`` and scores the
  returned ``.trajectory``: an :class:`apf_mav.outcome.Trajectory` of the *true* states
  in scenario time, one row per tick, built with
  :func:`apf_mav.sim.obstacles.truth_trajectory` (the goal from the scenario, the
  clearance from :mod:`apf_mav.outcome`), the planner configured from the scenario's
  ``[planner]`` table. Until that function exists the mode reports itself not
  available, with the reason.

A mode is a :class:`ModeRunner`: ``status()`` (available or why not) and
``run(scenario, seed)`` returning an :class:`apf_mav.outcome.Outcome`, so both modes give
the very same per-run metrics. :func:`runner_for` picks the runner for a :class:`Mode`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

from apf_mav.outcome import Outcome, Trajectory, summarize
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

    def run(self, scenario: Scenario, seed: int) -> Outcome: ...


class ExactRunner:
    """Exact obstacle states, kinematic robot: the offline runner."""

    mode = Mode.EXACT

    def status(self) -> ModeStatus:
        return ModeStatus(True, "exact obstacle and goal states; kinematic robot "
                                "(q += v_cmd dt); apf_mav.sim.runner")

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
            from apf_mav.sim.chain import run_chain  # noqa: F401
        except ImportError as exc:
            return ModeStatus(False, "not available: apf_mav.sim.chain.run_chain is not on "
                                     f"this branch yet ({exc})")
        return ModeStatus(True, "world tracks with noise and dropout -> TrackTable Kalman "
                                "estimates -> planner -> simulated vehicle (the mock's "
                                "velocity response); apf_mav.sim.chain")

    def run(self, scenario: Scenario, seed: int) -> Outcome:
        from apf_mav.sim.chain import run_chain

        result = run_chain(scenario, seed=seed)
        traj: Trajectory = result.trajectory
        spec = scenario.spec
        return summarize(traj, spec.capture_radius_m, spec.capture_speed_m_s)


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
