"""Helpers for the offline tests: a companion config, a scenario, a chain with a
simulated vehicle (:class:`flight_link.FlightLink`) on the chain's manual clock, and the
setpoints, commands and states a run produced."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from flight_link import FlightLink

from apf_mav.companion.clock import ManualClock
from apf_mav.companion.config import CompanionConfig, config_from_dict
from apf_mav.companion.engagement import State
from apf_mav.scenario import Scenario
from apf_mav.sim.chain import Chain, ChainResult
from sitl.autopilot_config import AutopilotConfig
from sitl.sensor import SensorSettings


def merged(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for k, v in extra.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) else v
    return out


def companion_cfg(dialect: str = "px4", vehicle: str = "multicopter",
                  **sections: dict[str, Any]) -> CompanionConfig:
    """A companion config for offline runs (auto engage, 20 Hz, status at 10 Hz; operator
    commands from this computer, as the shipped config)."""
    base: dict[str, Any] = {
        "vehicle": {"name": "uav1", "dialect": dialect, "type": vehicle},
        "commands": {"operators": [{"interfaces": ["lo"]}]},
        "planner": {"vehicle": {"max_speed_m_s": 3.0, "max_accel_m_s2": 3.0}},
        "engage": {"mode": "auto", "takeoff_altitude_m": 2.0},
        "loop": {"rate_hz": 20.0, "max_climb_m_s": 1.5},
        "status": {"rate_hz": 10.0},
    }
    return config_from_dict(merged(base, sections), env={})


def scenario(goal: Sequence[float] = (5.0, 0.0), goal_vel: Sequence[float] = (0.0, 0.0),
             robot: Sequence[float] = (0.0, 0.0), duration_s: float = 60.0,
             obstacles: Sequence[dict[str, Any]] = ()) -> Scenario:
    """A 2-D scenario: a goal moving at constant velocity, optional obstacles."""
    return Scenario.from_dict({
        "name": "offline", "ndim": 2, "duration_s": duration_s, "dt_s": 0.3,
        "robot": {"position": list(robot), "radius_m": 0.5},
        "goal": {"motion": "constant_acceleration", "position": list(goal),
                 "velocity": list(goal_vel), "acceleration": [0.0, 0.0]},
        "obstacles": list(obstacles)})


def make_chain(cfg: CompanionConfig, sc: Scenario, *, seed: int = 0,
               sensor: SensorSettings | None = None, start_on: str = "engaged",
               duration_s: float | None = None, params: dict[str, float] | None = None,
               max_s: float = 600.0, link_class: type[FlightLink] = FlightLink) -> Chain:
    """A chain whose vehicle is a :class:`FlightLink` (or ``link_class``) at the
    scenario's start."""
    start = [float(x) for x in sc.spec.robot.position] + [0.0]
    apc = AutopilotConfig(dialect=cfg.vehicle.dialect, vehicle=cfg.vehicle.type,
                          params=params or {})

    def link(clock: ManualClock) -> FlightLink:
        return link_class(clock.monotonic, start_ned_m=start[:3], config=apc)

    return Chain(cfg, sc, link, sensor=sensor or SensorSettings(rate_hz=20.0),
                 seed=seed, start_on=start_on, duration_s=duration_s,
                 max_s=max_s)


def vehicle(chain: Chain) -> FlightLink:
    link = chain.link
    if not isinstance(link, FlightLink):
        raise TypeError(f"the chain's link is a {type(link).__name__}, not a FlightLink")
    return link


def setpoints(result: ChainResult) -> list[tuple[float, np.ndarray, np.ndarray | None]]:
    """(monotonic s, velocity, acceleration) of every setpoint the tick sent."""
    return [(r.inputs.clock.mono_s, r.outputs.setpoint.vel_ned_m_s,
             r.outputs.setpoint.acc_ned_m_s2)
            for r in result.records if r.outputs.setpoint is not None]


def first(result: ChainResult, state: State, after_s: float = -np.inf) -> float:
    """Monotonic time of the first tick that decided ``state`` (after ``after_s``)."""
    for r in result.records:
        if r.inputs.clock.mono_s > after_s and r.outputs.decision.state == state:
            return r.inputs.clock.mono_s
    raise AssertionError(f"{state} never reached; states: {states(result)}")


def states(result: ChainResult) -> list[State]:
    """The sequence of distinct states the run went through."""
    out: list[State] = []
    for r in result.records:
        if not out or out[-1] != r.outputs.decision.state:
            out.append(r.outputs.decision.state)
    return out
