"""The quality suite: every planner on the same generated scenarios, aggregated.

Work items are (scenario index, planner key); a worker regenerates scenario ``index`` of the
suite from its seed (cheap and exact), runs it and returns a :class:`RunMetrics`. The three
potential fields run through the offline runner (:func:`apf_mav.sim.runner.run_scenario`);
ORCA through :func:`apf_mav.bench.orca.run_orca` with the same kinematics. Every run's
metrics are computed by :func:`apf_mav.bench.metrics.summarize` from its trajectory, so
every planner is scored by the same code.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.bench import generator
from apf_mav.bench.metrics import RunMetrics, Trajectory, aggregate, summarize
from apf_mav.bench.params import ORCA, PAPER_TABLE, PLANNER_TABLES

log = logging.getLogger(__name__)

APF_PLANNERS = ("yin2009", "ge_cui2002", "khatib1986")
#: Rows besides the tuned planners: the paper's untuned gains.
EXTRA_ROWS = ("yin2009_paper",)


@dataclass(frozen=True, slots=True)
class Job:
    """One run: scenario ``index`` of suite ``seed`` with ``planner`` and its settings."""

    seed: int
    index: int
    planner: str
    settings: tuple[tuple[str, Any], ...]


def _trajectory_of(result: Any) -> Trajectory:
    ndim = result.scenario.ndim
    col = result.column
    axes = "xyz"[:ndim]
    return Trajectory(
        t_s=col("t"),
        robot_pos_m=np.stack([col(f"robot_{a}") for a in axes], axis=1),
        robot_vel_m_s=np.stack([col(f"robot_v{a}") for a in axes], axis=1),
        goal_pos_m=np.stack([col(f"goal_{a}") for a in axes], axis=1),
        goal_vel_m_s=np.stack([col(f"goal_v{a}") for a in axes], axis=1),
        goal_acc_m_s2=np.asarray(result.goal_acc, float),
        clearance_m=col("min_clearance_m"),
    )


def run_job(job: Job) -> RunMetrics:
    """Run one job (in a worker process or inline)."""
    from apf_mav.scenario import Scenario

    raw = generator.generate_scenario(job.seed, job.index)
    family = generator.scenario_family(raw)
    settings = dict(job.settings)
    if job.planner == "orca":
        from apf_mav.bench.orca import OrcaParams, run_orca

        scen = Scenario.from_dict(generator.strip_private(raw, {"model": "yin2009"}))
        summary = run_orca(scen, OrcaParams(**settings), generator.MAX_SPEED_M_S,
                           generator.MAX_ACCEL_M_S2)
    else:
        from apf_mav.sim.runner import run_scenario

        scen = Scenario.from_dict(generator.strip_private(raw, settings))
        result = run_scenario(scen)
        summary = summarize(_trajectory_of(result), scen.spec.capture_radius_m,
                            scen.spec.capture_speed_m_s)
        if bool(result.summary.get("captured")) != summary["captured"]:
            log.warning("%s %s: runner says captured=%s, bench says %s", raw["name"],
                        job.planner, result.summary.get("captured"), summary["captured"])
    return RunMetrics(scenario=raw["name"], planner=job.planner, family=family,
                      ndim=int(raw["ndim"]), **summary)


def planner_settings(name: str) -> dict[str, Any]:
    """The tuned settings the benchmark uses for ``name`` (a planner table or ORCA's)."""
    if name == "orca":
        return dict(ORCA)
    if name == "yin2009_paper":
        return dict(PAPER_TABLE)
    return dict(PLANNER_TABLES[name])


def jobs_for(seed: int, indices: Iterable[int], planners: Mapping[str, Mapping[str, Any]],
             orca_2d_only: bool = True) -> list[Job]:
    """Every (scenario, planner) job; ORCA only on the 2-D scenarios."""
    out = []
    for index in indices:
        ndim = None
        for name, settings in planners.items():
            if name == "orca" and orca_2d_only:
                if ndim is None:
                    ndim = int(generator.generate_scenario(seed, index)["ndim"])
                if ndim != 2:
                    continue
            out.append(Job(seed, index, name, tuple(sorted(settings.items()))))
    return out


def run_jobs(jobs: Sequence[Job], workers: int) -> list[RunMetrics]:
    """Run the jobs, in ``workers`` processes when more than one (order kept)."""
    if workers <= 1 or len(jobs) < 8:
        return [run_job(j) for j in jobs]
    ctx = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    with ctx.Pool(workers) as pool:
        return pool.map(run_job, jobs, chunksize=max(1, len(jobs) // (workers * 8)))


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def aggregate_by_planner(runs: Sequence[RunMetrics]) -> dict[str, dict[str, Any]]:
    names = list(dict.fromkeys(r.planner for r in runs))
    return {n: aggregate([r for r in runs if r.planner == n]) for n in names}


def aggregate_by(runs: Sequence[RunMetrics], key: str) -> dict[str, dict[str, dict[str, Any]]]:
    """Per value of ``key`` (``family`` or ``ndim``), the per-planner blocks."""
    groups = sorted({str(getattr(r, key)) for r in runs})
    return {g: aggregate_by_planner([r for r in runs if str(getattr(r, key)) == g])
            for g in groups}
