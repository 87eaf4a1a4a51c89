"""One benchmark run: quality (every mode), compute, latency; ``bench.json`` and the plot."""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from apf_mav.bench import generator, orca, quality, report
from apf_mav.bench.assumptions import FILTER_ASSUMPTIONS
from apf_mav.bench.metrics import RunMetrics
from apf_mav.bench.modes import Mode, runner_for

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BenchOptions:
    """What to run: output directory, quick mode, suite seed and size, workers, latency,
    the modes to fly."""

    out_dir: Path
    quick: bool
    seed: int
    scenarios: int
    workers: int | None = None
    latency: bool = True
    modes: tuple[Mode, ...] = (Mode.EXACT, Mode.CHAIN)


def _planners(notes: list[str]) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    planners: dict[str, dict[str, Any]] = {n: quality.planner_settings(n)
                                           for n in quality.APF_PLANNERS}
    for extra in quality.EXTRA_ROWS:
        planners[extra] = quality.planner_settings(extra)
    for name in (*quality.APF_PLANNERS, *quality.EXTRA_ROWS):  # the filter's effect
        planners[name + quality.NOFILTER] = quality.planner_settings(name + quality.NOFILTER)
    ok, orca_info = orca.available()
    if ok:
        planners["orca"] = quality.planner_settings("orca")
    else:
        notes.append(f"quality: ORCA not run: {orca_info}")
    return planners, {"available": ok, "detail": orca_info,
                      "scenarios": "2-D only (RVO2 is 2-D); exact mode only"}


def _mode_block(runs: list[RunMetrics], status: Any, ran: bool,
                seconds: float) -> dict[str, Any]:
    return {"available": status.available, "ran": ran, "detail": status.detail,
            "runs": len(runs), "seconds": round(seconds, 1),
            "quality": quality.aggregate_by_planner(runs),
            "quality_by_family": quality.aggregate_by(runs, "family"),
            "quality_by_ndim": quality.aggregate_by(runs, "ndim"),
            "assumed_collisions": quality.assumed_collisions(runs)}


def _quality(options: BenchOptions, notes: list[str]) -> tuple[dict[str, Any], dict[str, Any],
                                                                list[RunMetrics]]:
    planners, orca_info = _planners(notes)
    workers = options.workers or quality.default_workers()
    if options.seed == generator.TUNING_SEED:
        notes.append(f"quality: seed {options.seed} is the tuning suite's: these numbers are "
                     "not an independent evaluation")
    blocks: dict[str, Any] = {}
    every: list[RunMetrics] = []
    for mode in Mode:
        status = runner_for(mode).status()
        wanted = mode in options.modes
        runs: list[RunMetrics] = []
        t0 = time.perf_counter()
        if wanted and status.available:
            indices = range(options.scenarios)
            skipped = quality.unsupported(options.seed, indices, mode)
            if skipped:
                fams = sorted({generator.family_of(k) for k in skipped})
                notes.append(f"quality: mode {mode.value} does not fly {len(skipped)} "
                             f"scenario(s) ({', '.join(fams)})")
            jobs = quality.jobs_for(options.seed, indices, planners, mode=mode)
            runs = quality.run_jobs(jobs, workers)
            log.info("quality %s: %d runs in %.1f s on %d worker(s)", mode.value, len(runs),
                     time.perf_counter() - t0, workers)
        elif wanted:
            notes.append(f"quality: mode {mode.value} {status.detail}")
        else:
            notes.append(f"quality: mode {mode.value} not requested in this run")
        blocks[mode.value] = _mode_block(runs, status, bool(runs),
                                         time.perf_counter() - t0)
        every += runs
    info = {"planners": planners, "orca": orca_info, "workers": workers,
            "runs": len(every)}
    return info, blocks, every


def run_bench(options: BenchOptions) -> dict[str, Any]:
    """Run everything, write ``bench.json`` and ``quality.png``, return the data."""
    notes: list[str] = []
    started = time.perf_counter()
    info, modes, runs = _quality(options, notes)
    from apf_mav.bench.compute import run_compute

    compute = run_compute(options.quick, notes)
    null = {"p50": None, "p99": None}
    latency: dict[str, Any] = {"latency_ms": dict(null), "jitter_ms": dict(null),
                               "rss_mb": None, "detail": {}}
    if options.latency:
        from apf_mav.bench.latency import run_latency

        latency = run_latency(options.quick, notes)
    else:
        notes.append("latency: not measured in this run (--no-latency)")
    exact = [r for r in runs if r.mode == Mode.EXACT.value]
    data: dict[str, Any] = {
        "modes": modes,
        "suite": {"seed": options.seed, "scenarios": options.scenarios,
                  "tuning_seed": generator.TUNING_SEED,
                  "families": quality.suite_labels(exact or runs),
                  "labels": quality.scenario_labels(exact or runs),
                  "filter_assumptions": asdict(FILTER_ASSUMPTIONS)},
        "compute": compute,
        "latency_ms": latency["latency_ms"],
        "jitter_ms": latency["jitter_ms"],
        "rss_mb": latency["rss_mb"],
        "latency_detail": latency["detail"],
        "machine": report.machine_info(),
        "config": {"seed": options.seed, "scenarios": options.scenarios,
                   "quick": options.quick, "modes": [m.value for m in options.modes],
                   "dt_s": generator.DT_S, "duration_s": generator.DURATION_S,
                   "robot_radius_m": generator.ROBOT_RADIUS_M,
                   "capture_radius_m": generator.CAPTURE_RADIUS_M,
                   "capture_speed_m_s": generator.CAPTURE_SPEED_M_S,
                   "control_effort": "sum over steps of |dv/dt|^2 dt, m^2/s^3",
                   **info, "total_seconds": round(time.perf_counter() - started, 1)},
        "notes": notes,
    }
    report.write_bench(options.out_dir / "bench.json", data)
    clearances: dict[str, list[float]] = {}
    by_planner: dict[str, Any] = {}
    for mode, block in modes.items():
        for name, entry in block["quality"].items():
            key = name if mode == Mode.EXACT.value else f"{name} ({mode})"
            by_planner[key] = entry
            clearances[key] = [r.min_clearance_m for r in runs
                               if r.planner == name and r.mode == mode]
    if by_planner:
        report.plot_quality(by_planner, clearances, options.out_dir / "quality.png")
    return data
