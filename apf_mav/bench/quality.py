"""The quality suite: every planner, in every mode, on the same generated scenarios.

Work items are (scenario index, planner, mode); a worker regenerates scenario ``index`` of
the suite from its seed (cheap and exact), labels it against the safety filter's
assumptions (:mod:`apf_mav.bench.assumptions`), flies it in the job's mode
(:mod:`apf_mav.bench.modes`; ORCA in the exact mode only, through
:func:`apf_mav.bench.orca.run_orca`) and returns a :class:`RunMetrics`. Every run is
scored by :mod:`apf_mav.outcome`, so every planner and mode is scored by the same code.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from apf_mav.bench import generator
from apf_mav.bench.assumptions import VIOLATIONS, check_scenario
from apf_mav.bench.metrics import RunMetrics, aggregate
from apf_mav.bench.modes import Mode, runner_for
from apf_mav.bench.params import ORCA, PAPER_TABLE, PLANNER_TABLES

log = logging.getLogger(__name__)

APF_PLANNERS = ("yin2009", "ge_cui2002", "khatib1986")
#: Rows besides the tuned planners: the paper's untuned gains.
EXTRA_ROWS = ("yin2009_paper",)
#: A row named ``<planner>_nofilter`` flies ``<planner>`` with the safety filter off
#: (``[planner.safety] mode = "off"``): the with/without comparison, exact mode only.
NOFILTER = "_nofilter"
#: The planners the chain mode flies (each chain run costs about five exact ones): the
#: default planner and the strongest baseline; the rest fly the exact mode only.
CHAIN_PLANNERS = ("yin2009", "ge_cui2002")


@dataclass(frozen=True, slots=True)
class Job:
    """One run: scenario ``index`` of suite ``seed`` with ``planner`` and its settings."""

    seed: int
    index: int
    planner: str
    settings: tuple[tuple[str, Any], ...]
    mode: Mode = Mode.EXACT


def run_job(job: Job) -> RunMetrics:
    """Run one job (in a worker process or inline)."""
    from apf_mav.scenario import Scenario

    raw = generator.generate_scenario(job.seed, job.index)
    settings = dict(job.settings)
    is_orca = job.planner == "orca"
    scen = Scenario.from_dict(generator.strip_private(
        raw, {"model": "yin2009"} if is_orca else settings))
    label = check_scenario(scen)
    if is_orca:
        from apf_mav.bench.orca import OrcaParams, run_orca

        outcome = run_orca(scen, OrcaParams(**settings), generator.MAX_SPEED_M_S,
                           generator.MAX_ACCEL_M_S2)
    else:
        outcome = runner_for(job.mode).run(scen, seed=job.seed * 100_003 + job.index)
    return RunMetrics.of(outcome, scenario=raw["name"], planner=job.planner,
                         mode=job.mode.value, family=generator.scenario_family(raw),
                         ndim=int(raw["ndim"]), assumptions_hold=label.holds,
                         violations=label.violations)


def planner_settings(name: str) -> dict[str, Any]:
    """The tuned settings the benchmark uses for ``name`` (a planner table or ORCA's;
    ``<planner>_nofilter``: that table with the safety filter off)."""
    if name.endswith(NOFILTER):
        table = planner_settings(name[: -len(NOFILTER)])
        return {**table, "safety": {**table.get("safety", {}), "mode": "off"}}
    if name == "orca":
        return dict(ORCA)
    if name == "yin2009_paper":
        return dict(PAPER_TABLE)
    return dict(PLANNER_TABLES[name])


def jobs_for(seed: int, indices: Iterable[int], planners: Mapping[str, Mapping[str, Any]],
             orca_2d_only: bool = True, mode: Mode = Mode.EXACT) -> list[Job]:
    """Every (scenario, planner) job in ``mode``; ORCA only on the 2-D scenarios and only
    in the exact mode (it is not the daemon's planner); the chain mode flies
    :data:`CHAIN_PLANNERS` only (no ``_nofilter`` rows); a scenario the mode cannot fly
    (:meth:`ModeRunner.supports`) is left out (:func:`unsupported` lists them)."""
    out = []
    skip = set(unsupported(seed, indices, mode)) if mode is not Mode.EXACT else set()
    for index in indices:
        if index in skip:
            continue
        ndim = None
        for name, settings in planners.items():
            if mode is Mode.CHAIN and name not in CHAIN_PLANNERS:
                continue
            if name == "orca":
                if mode is not Mode.EXACT:
                    continue
                if orca_2d_only:
                    if ndim is None:
                        ndim = int(generator.generate_scenario(seed, index)["ndim"])
                    if ndim != 2:
                        continue
            out.append(Job(seed, index, name, tuple(sorted(settings.items())), mode))
    return out


def unsupported(seed: int, indices: Iterable[int], mode: Mode) -> list[int]:
    """The scenario indices ``mode`` cannot fly."""
    from apf_mav.scenario import Scenario

    runner = runner_for(mode)
    out = []
    for index in indices:
        raw = generator.generate_scenario(seed, index)
        if not runner.supports(Scenario.from_dict(generator.strip_private(
                raw, {"model": "yin2009"}))):
            out.append(index)
    return out


def run_jobs(jobs: Sequence[Job], workers: int) -> list[RunMetrics]:
    """Run the jobs, in ``workers`` processes when more than one (order kept)."""
    if workers <= 1 or len(jobs) < 8:
        return [run_job(j) for j in jobs]
    ctx = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    with ctx.Pool(workers) as pool:
        return pool.map(run_job, jobs, chunksize=max(1, len(jobs) // (workers * 16)))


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


def suite_labels(runs: Sequence[RunMetrics]) -> dict[str, dict[str, Any]]:
    """Per family: scenarios, how many lie inside the filter's assumptions, and how many
    break each assumption (from the runs' labels, one count per scenario)."""
    seen: dict[str, RunMetrics] = {}
    for r in runs:
        seen.setdefault(r.scenario, r)
    out: dict[str, dict[str, Any]] = {}
    for r in seen.values():
        fam = out.setdefault(r.family, {"scenarios": 0, "assumptions_hold": 0,
                                        "violations": dict.fromkeys(VIOLATIONS, 0)})
        fam["scenarios"] += 1
        fam["assumptions_hold"] += int(r.assumptions_hold)
        for v in r.violations:
            fam["violations"][v] += 1
    return dict(sorted(out.items()))


def scenario_labels(runs: Sequence[RunMetrics]) -> dict[str, dict[str, Any]]:
    """Per scenario: family, dimension and the filter-assumption label."""
    out: dict[str, dict[str, Any]] = {}
    for r in runs:
        out.setdefault(r.scenario, {"family": r.family, "ndim": r.ndim,
                                    "assumptions_hold": r.assumptions_hold,
                                    "violations": list(r.violations)})
    return dict(sorted(out.items()))


def assumed_collisions(runs: Sequence[RunMetrics]) -> list[dict[str, Any]]:
    """Every run that collided although its scenario lies inside the filter's assumptions
    (each one wants an explanation)."""
    return [{"scenario": r.scenario, "planner": r.planner, "family": r.family,
             "collisions": r.collisions, "min_clearance_m": r.min_clearance_m}
            for r in runs if r.assumptions_hold and r.collisions > 0]
