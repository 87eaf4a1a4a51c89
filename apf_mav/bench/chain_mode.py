"""The chain mode: a scenario through the daemon's own tick, offline (issue 9 item 5).

:func:`run_chain_mode` flies one scenario with :class:`apf_mav.sim.chain.Chain`: the
companion's own loop and tick (drain -> Kalman table -> planner -> engagement machine ->
setpoint) fed by the scenario's tracks through the SITL world's sensor model
(:data:`CHAIN_SENSOR`: noise, dropout, latency), commanding a simulated vehicle with the
mock autopilot's flight rules, velocity response and limits (a PX4 multicopter), on a
manual clock. The companion engages on its own (``engage.mode = auto``: arm, take off to
the scenario's height, OFFBOARD); the scenario clock starts when it is ENGAGED and the
run ends at the scenario's duration. Every tick's *true* vehicle state is recorded and
scored by :mod:`apf_mav.outcome` (:func:`apf_mav.sim.obstacles.truth_trajectory`), as in
the exact mode.

The planner is the scenario's ``[planner]`` table (the benchmark's per-planner table, the
same as in the exact mode) with the scenario's robot radius and its moving interval
``dt_s``; the rest of the companion's config is its defaults. The vehicle comes from
``make_link(clock, start_ned_m)``: by default ``sitl.simlink.SimulatedVehicleLink`` (the
simulated vehicle of the sitl package); :func:`default_link_factory` says whether it is
there. Chasers are not flown here: the simulated world source evaluates motions of time
only (:func:`supports`).
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.outcome import Outcome, Trajectory, summarize
from apf_mav.scenario import Scenario
from sitl.autopilot_config import AutopilotConfig
from sitl.sensor import SensorSettings

#: The tracks' sensor model in the chain mode: 20 Hz, 0.1 m / 0.1 m/s noise (1 sigma per
#: axis), 10 % of the samples lost, 30 ms from measurement to arrival.
CHAIN_SENSOR = SensorSettings(rate_hz=20.0, position_std_m=0.1, velocity_std_m_s=0.1,
                              dropout_probability=0.1, latency_s=0.03)
#: The companion's loop rate and the take-off height of a 2-D scenario (m).
LOOP_RATE_HZ = 20.0
PLANE_ALTITUDE_M = 2.5
#: Simulated seconds after which a run is cut whatever happened (take-off included).
MAX_RUN_S = 120.0

LinkFactory = Callable[[Any, list[float]], Any]


#: The companion's per-event log lines (gated tracks, state changes) are not wanted once
#: per run in a benchmark of a thousand runs: below this level they are dropped.
QUIET_LEVEL = logging.ERROR


@contextlib.contextmanager
def _quiet(names: tuple[str, ...] = ("apf_mav.companion", "apf_mav.estimation")
           ) -> Iterator[None]:
    loggers = [logging.getLogger(n) for n in names]
    before = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(lg.getEffectiveLevel(), QUIET_LEVEL))
    try:
        yield
    finally:
        for lg, level in zip(loggers, before, strict=True):
            lg.setLevel(level)


def supports(scenario: Scenario) -> bool:
    """Whether the chain mode can fly ``scenario`` (not with chasers)."""
    return not scenario.reactive


def default_link_factory(dialect: str = "px4", vehicle: str = "multicopter",
                         model: str | None = None) -> tuple[LinkFactory | None, str]:
    """The simulated vehicle link (``sitl.simlink``) as a factory, or None and why not.

    ``model``: the multicopter's velocity response (``[autopilot.dynamics] model``;
    None: the mock's default).
    """
    try:
        from sitl.simlink import SimulatedVehicleLink
    except ImportError as exc:
        return None, f"sitl.simlink.SimulatedVehicleLink cannot be imported ({exc})"
    dynamics = {} if model is None else {"model": model}
    cfg = AutopilotConfig.model_validate({"dialect": dialect, "vehicle": vehicle,
                                          "dynamics": dynamics})

    def make(clock: Any, start_ned_m: list[float]) -> Any:
        return SimulatedVehicleLink(cfg, initial_position_ned=start_ned_m, clock=clock)

    name = {"px4": "PX4", "ardupilot": "ArduPilot"}[dialect]
    return make, (f"sitl.simlink.SimulatedVehicleLink ({name} {vehicle}, velocity "
                  f"response {cfg.dynamics.model})")


def shipped_estimation() -> dict[str, Any]:
    """The ``[estimation]`` table of the shipped ``companion.toml`` (the product's)."""
    return dict(_shipped_estimation())


@functools.cache
def _shipped_estimation() -> dict[str, Any]:
    import tomllib

    from apf_mav.paths import shipped_config

    with shipped_config("companion").open("rb") as fh:
        return dict(tomllib.load(fh).get("estimation", {}))


def companion_config(scenario: Scenario) -> Any:
    """The companion's config for one scenario (see the module docstring)."""
    from apf_mav.companion.config import config_from_dict

    spec = scenario.spec
    planner = dict(spec.planner)
    planner["vehicle"] = {**dict(planner.get("vehicle") or {}),
                          "robot_radius_m": spec.robot.radius_m}
    height = -float(spec.robot.position[2]) if spec.ndim == 3 else PLANE_ALTITUDE_M
    return config_from_dict({
        "vehicle": {"name": "uav1", "dialect": "px4", "type": "multicopter",
                    "ndim": spec.ndim},
        "planner": planner,
        "estimation": shipped_estimation(),
        "engage": {"mode": "auto", "takeoff_altitude_m": max(height, 0.5)},
        "loop": {"rate_hz": LOOP_RATE_HZ, "planner_dt_s": spec.dt_s},
        # as the shipped companion.toml: operators on loopback (no session here; without
        # them every run would log that operator commands will be refused)
        "commands": {"operators": [{"interfaces": ["lo"]}]},
    }, env={})


def start_position(scenario: Scenario) -> list[float]:
    """Where the simulated vehicle starts: above the robot's start at the scenario's
    height (the take-off is not part of the scenario; a multicopter that starts in the
    air starts armed and holding, so the companion engages without one)."""
    spec = scenario.spec
    height = -float(spec.robot.position[2]) if spec.ndim == 3 else PLANE_ALTITUDE_M
    return [float(x) for x in spec.robot.position[:2]] + [-height]


@dataclass
class ChainRun:
    """One flown scenario: the true trajectory, and the chain (its records: every tick's
    inputs and outputs, the plans and the filter's reports)."""

    trajectory: Trajectory
    chain: Any
    result: Any


def fly(scenario: Scenario, seed: int, make_link: LinkFactory | None = None) -> ChainRun:
    """Fly ``scenario`` through the daemon's tick; the true trajectory and the records.

    Raises
    ------
    ValueError
        For a scenario the chain mode cannot fly (chasers), or with no vehicle link.
    """
    from apf_mav.sim.chain import Chain
    from apf_mav.sim.obstacles import truth_trajectory

    if not supports(scenario):
        raise ValueError(f"{scenario.name}: the chain mode does not fly chasers")
    if make_link is None:
        make_link, why = default_link_factory()
        if make_link is None:
            raise ValueError(f"chain mode: no simulated vehicle: {why}")
    factory: LinkFactory = make_link
    spec = scenario.spec
    n = spec.ndim
    start = start_position(scenario)
    chain = Chain(companion_config(scenario), scenario,
                  lambda clock: factory(clock, start), sensor=CHAIN_SENSOR,
                  seed=seed, duration_s=spec.duration_s, max_s=MAX_RUN_S)
    rows: dict[str, list[Any]] = {"t": [], "q": [], "v": [], "o": []}

    def record(c: Chain) -> None:
        t = c.world.scenario_time_s()
        if t is None or t > spec.duration_s + 1e-9 or (rows["t"] and t <= rows["t"][-1]):
            return
        truth = c.link.truth()  # type: ignore[attr-defined]
        rows["t"].append(float(t))
        rows["q"].append(np.asarray(truth.pos_ned_m, float)[:n].copy())
        rows["v"].append(np.asarray(truth.vel_ned_m_s, float)[:n].copy())
        rows["o"].append(np.array([o.motion.at(t).pos for o in scenario.obstacles],
                                  float).reshape(len(scenario.obstacles), n))

    chain.every_tick(record)
    with _quiet():
        result = chain.run()
    if not rows["t"]:
        raise ValueError(f"{scenario.name}: the companion never engaged in the chain mode "
                         f"within {MAX_RUN_S} s")
    traj = truth_trajectory(scenario, np.asarray(rows["t"]), np.asarray(rows["q"]),
                            np.asarray(rows["v"]), np.stack(rows["o"]))
    return ChainRun(traj, chain, result)


def run_chain_mode(scenario: Scenario, seed: int,
                   make_link: LinkFactory | None = None) -> Outcome:
    """Fly ``scenario`` through the daemon's tick; its outcome from the true states.

    Raises
    ------
    ValueError
        For a scenario the chain mode cannot fly (chasers), or with no vehicle link.
    """
    spec = scenario.spec
    run = fly(scenario, seed, make_link)
    return summarize(run.trajectory, spec.capture_radius_m, spec.capture_speed_m_s)
