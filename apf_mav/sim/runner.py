"""The offline closed-loop runner: a scenario, the planner, the paper's discrete process.

Each moving interval ``dt`` (Yin et al. 2009, section 3): the planner sees the robot's
position and velocity, the goal's and the obstacles' true kinematics at ``t``, and gives a
velocity setpoint; the robot then moves with exactly that velocity for ``dt``:
``q <- q + v_cmd dt``, ``v <- v_cmd``. Rows are recorded at ``t = 0, dt, ..., N dt`` with
``N = round(duration / dt)`` (the state at ``t`` and the force computed there). Chasers
(obstacles that react to the robot) are stepped by :class:`apf_mav.sim.obstacles.ObstacleStates`.

The ``min_clearance_m`` column and ``summary.json`` are the referee's, computed by
:mod:`apf_mav.outcome` from the true states (the same code as the SITL world's monitor and
the benchmark).

:func:`run_scenario` is pure (no files, no clock, deterministic) and returns a
:class:`RunResult`; :func:`write_outputs` writes ``summary.json``, ``trajectory.csv`` and
``trajectory.png`` (DESIGN.md's contracts).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from apf_mav.core.params import MODELS, PlannerConfig
from apf_mav.core.planner import Obstacles, Planner, PlanStep, RobotState, TargetState
from apf_mav.core.presets import PRESETS
from apf_mav.outcome import (
    TRAJECTORY_BASE_COLUMNS,
    Trajectory,
    clearance_rows,
    min_clearance,
    summarize,
    trajectory_columns,
)
from apf_mav.scenario import Kinematics, PolygonShape, Scenario, ScenarioError
from apf_mav.sim.obstacles import ObstacleStates

#: DESIGN.md's trajectory.csv columns (defined once, in :mod:`apf_mav.outcome`).
BASE_COLUMNS = TRAJECTORY_BASE_COLUMNS


@dataclass(frozen=True, slots=True)
class RunResult:
    """One closed-loop run.

    ``summary``: DESIGN.md's summary.json fields; ``columns``/``rows``: the trajectory
    (rows (N+1, C), local NED metres, z = 0 in 2-D); ``robot_acc`` (N+1, n) and
    ``goal_acc`` (N+1, n): accelerations (m/s^2); ``modes``: the planner mode per row;
    ``converged``: the implicit solve's flag per row; ``repulsing_ids`` per row: indices of
    obstacles whose repulsion was active; ``config``: the planner configuration used.
    """

    scenario: Scenario
    config: PlannerConfig
    summary: dict[str, Any]
    columns: tuple[str, ...]
    rows: np.ndarray
    robot_acc: np.ndarray
    goal_acc: np.ndarray
    modes: tuple[str, ...]
    converged: tuple[bool, ...]
    active: np.ndarray

    def column(self, name: str) -> np.ndarray:
        return self.rows[:, self.columns.index(name)]

    def first_active_times(self) -> list[float | None]:
        """Per obstacle, the first time (s) its repulsion was active, None if never."""
        t = self.column("t")
        out: list[float | None] = []
        for k in range(self.active.shape[1]):
            hits = np.flatnonzero(self.active[:, k])
            out.append(float(t[hits[0]]) if hits.size else None)
        return out


def planner_config(scenario: Scenario, planner_name: str | None = None) -> PlannerConfig:
    """The scenario's ``[planner]`` table as a config, the robot radius from ``[robot]``.

    ``planner_name`` overrides ``[planner] model`` (and drops a preset made for another
    model).

    Raises
    ------
    ScenarioError
        On an unknown model, key or out-of-range value (the message names it).
    """
    where = f"{scenario.source}: " if scenario.source else ""
    table = dict(scenario.spec.planner)
    r_rob = scenario.spec.robot.radius_m
    vehicle = dict(table.get("vehicle") or {})
    if "robot_radius_m" in vehicle and float(vehicle["robot_radius_m"]) != r_rob:
        raise ScenarioError(f"{where}[planner.vehicle] robot_radius_m = "
                            f"{vehicle['robot_radius_m']} differs from [robot] radius_m = "
                            f"{r_rob}; set it once, in [robot]")
    table["vehicle"] = {**vehicle, "robot_radius_m": r_rob}
    if planner_name is not None:
        if planner_name not in MODELS:
            raise ScenarioError(f"planner must be one of {', '.join(MODELS)}, "
                                f"got {planner_name!r}")
        preset = PRESETS.get(str(table.get("preset")))
        if preset is not None and preset["model"] != planner_name:
            table.pop("preset")
        table["model"] = planner_name
    try:
        return PlannerConfig.from_mapping(table)
    except ValueError as exc:
        raise ScenarioError(f"{where}[planner]: {exc}") from None


def _obstacles_at(scenario: Scenario, kin: list[Kinematics], radii: np.ndarray,
                  polygons: tuple[np.ndarray | None, ...] | None) -> Obstacles:
    n = scenario.ndim
    if not scenario.obstacles:
        return Obstacles.empty(n)
    return Obstacles(np.array([k.pos for k in kin]), np.array([k.vel for k in kin]),
                     np.array([k.acc for k in kin]), radii, polygons,
                     tuple(o.id for o in scenario.obstacles))


def _shapes(scenario: Scenario) -> tuple[np.ndarray, tuple[np.ndarray | None, ...] | None]:
    radii = np.array([o.radius_m for o in scenario.obstacles], dtype=float)
    polys = tuple(np.asarray(o.shape.vertices, float) if isinstance(o.shape, PolygonShape)
                  else None for o in scenario.obstacles)
    return radii, (polys if any(p is not None for p in polys) else None)


def _pad3(x: np.ndarray) -> np.ndarray:
    return x if x.shape[-1] == 3 else np.concatenate([x, np.zeros((*x.shape[:-1], 1))], -1)


def run_scenario(scenario: Scenario, planner_name: str | None = None) -> RunResult:
    """Run ``scenario`` closed loop with its planner (or ``planner_name``); pure function.

    Raises
    ------
    ScenarioError
        When the scenario's planner table is invalid.
    apf_mav.core.planner.PlannerError
        Should the planner ever refuse its input (a bug; the runner's inputs are finite).
    """
    spec = scenario.spec
    config = planner_config(scenario, planner_name)
    planner = Planner(config, scenario.ndim)
    dt, n_steps = spec.dt_s, max(1, round(spec.duration_s / spec.dt_s))
    radii, polygons = _shapes(scenario)
    q = np.asarray(spec.robot.position, float)
    v = np.asarray(spec.robot.velocity, float) if spec.robot.velocity else np.zeros_like(q)
    states = ObstacleStates(scenario)
    records: list[tuple[float, np.ndarray, np.ndarray, Any, Obstacles, PlanStep]] = []
    for step_idx in range(n_steps + 1):
        t = step_idx * dt
        g = scenario.goal.at(t)
        obs = _obstacles_at(scenario, states.at(t, q), radii, polygons)
        out = planner.step(RobotState(q, v), TargetState(g.pos, g.vel, g.acc), obs, t, dt)
        records.append((t, q, v, g, obs, out))
        q, v = q + out.vel_cmd_m_s * dt, out.vel_cmd_m_s
    return _assemble(scenario, config, records)


def _assemble(scenario: Scenario, config: PlannerConfig, records: list[Any]) -> RunResult:
    m, n = len(scenario.obstacles), scenario.ndim
    t = np.array([r[0] for r in records])
    q = np.array([r[1] for r in records])
    obs_pos = (np.stack([r[4].pos_m for r in records]) if m else np.zeros((len(t), 0, n)))
    # the referee's clearance from the true states (apf_mav.outcome), not the planner's
    clear = min_clearance(clearance_rows(q, scenario.spec.robot.radius_m, obs_pos,
                                         scenario.shapes()))
    pos = _pad3(q)
    vel = _pad3(np.array([r[2] for r in records]))
    gpos = _pad3(np.array([r[3].pos for r in records]))
    gvel = _pad3(np.array([r[3].vel for r in records]))
    force = _pad3(np.array([r[5].force_n for r in records]))
    rep = np.array([r[5].repulsing for r in records], float)
    cols = [t[:, None], pos, vel, gpos, gvel, force, clear[:, None], rep[:, None]]
    if m:
        cols.append(_pad3(obs_pos).reshape(len(t), 3 * m))
    rows = np.hstack(cols)
    active = np.array([r[5].active for r in records], dtype=bool).reshape(len(t), m)
    robot_acc = np.array([r[5].robot_acc_m_s2 for r in records])
    goal_acc = np.array([r[3].acc for r in records])
    result = RunResult(
        scenario=scenario, config=config, summary={}, columns=trajectory_columns(m),
        rows=rows, robot_acc=robot_acc, goal_acc=goal_acc,
        modes=tuple(r[5].mode for r in records),
        converged=tuple(r[5].converged for r in records), active=active)
    result.summary.update(summarise(result))
    return result


def trajectory_of(result: RunResult) -> Trajectory:
    """The run's true trajectory as :mod:`apf_mav.outcome` scores it (ndim components)."""
    n = result.scenario.ndim
    return Trajectory(t_s=result.column("t"), robot_pos_m=result.rows[:, 1:1 + n],
                      robot_vel_m_s=result.rows[:, 4:4 + n],
                      goal_pos_m=result.rows[:, 7:7 + n], goal_vel_m_s=result.rows[:, 10:10 + n],
                      goal_acc_m_s2=np.asarray(result.goal_acc, float),
                      clearance_m=result.column("min_clearance_m"))


def summarise(result: RunResult) -> dict[str, Any]:
    """DESIGN.md's summary.json fields of a run, by :func:`apf_mav.outcome.summarize`."""
    spec = result.scenario.spec
    outcome = summarize(trajectory_of(result), spec.capture_radius_m, spec.capture_speed_m_s)
    return outcome.summary(spec.name, result.config.model)


def _cell(value: float, name: str) -> str:
    if name == "repulsing":
        return str(int(value))
    return repr(float(value))


def write_csv(result: RunResult, path: Path) -> None:
    """``trajectory.csv``: DESIGN.md's header, one row per step (``inf`` clearance without
    obstacles; floats written exactly with ``repr``)."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(result.columns)
        for row in result.rows:
            writer.writerow([_cell(x, c) for x, c in zip(row, result.columns, strict=True)])


def write_outputs(result: RunResult, out_dir: Path | str) -> dict[str, Path]:
    """Write ``summary.json``, ``trajectory.csv`` and ``trajectory.png`` into ``out_dir``
    (created if missing); returns the paths by name."""
    from apf_mav.sim.plot import plot_trajectory

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"summary": out / "summary.json", "trajectory": out / "trajectory.csv",
             "plot": out / "trajectory.png"}
    paths["summary"].write_text(json.dumps(result.summary, indent=2, allow_nan=False) + "\n",
                                encoding="utf-8")
    write_csv(result, paths["trajectory"])
    plot_trajectory(result, paths["plot"])
    return paths


__all__ = ["BASE_COLUMNS", "RunResult", "planner_config", "run_scenario", "summarise",
           "trajectory_columns", "trajectory_of", "write_csv", "write_outputs"]
