"""One benchmark run: quality, compute, latency; ``bench.json`` and the plot."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apf_mav.bench import generator, orca, quality, report

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BenchOptions:
    """What to run: output directory, quick mode, suite seed and size, workers, latency."""

    out_dir: Path
    quick: bool
    seed: int
    scenarios: int
    workers: int | None = None
    latency: bool = True


def _quality(options: BenchOptions, notes: list[str]) -> tuple[dict[str, Any], dict[str, Any],
                                                                list[Any]]:
    planners: dict[str, dict[str, Any]] = {n: quality.planner_settings(n)
                                           for n in quality.APF_PLANNERS}
    for extra in quality.EXTRA_ROWS:
        planners[extra] = quality.planner_settings(extra)
    ok, orca_info = orca.available()
    if ok:
        planners["orca"] = quality.planner_settings("orca")
    else:
        notes.append(f"quality: ORCA not run: {orca_info}")
    jobs = quality.jobs_for(options.seed, range(options.scenarios), planners)
    workers = options.workers or quality.default_workers()
    t0 = time.perf_counter()
    runs = quality.run_jobs(jobs, workers)
    elapsed = time.perf_counter() - t0
    log.info("quality: %d runs in %.1f s on %d worker(s)", len(runs), elapsed, workers)
    info = {"planners": planners, "orca": {"available": ok, "detail": orca_info,
                                           "scenarios": "2-D only (RVO2 is 2-D)"},
            "runs": len(runs), "quality_seconds": round(elapsed, 1), "workers": workers}
    return info, quality.aggregate_by_planner(runs), runs


def run_bench(options: BenchOptions) -> dict[str, Any]:
    """Run everything, write ``bench.json`` and ``quality.png``, return the data."""
    notes: list[str] = []
    started = time.perf_counter()
    info, by_planner, runs = _quality(options, notes)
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
    families = sorted({r.family for r in runs})
    data: dict[str, Any] = {
        "quality": by_planner,
        "quality_by_family": quality.aggregate_by(runs, "family"),
        "quality_by_ndim": quality.aggregate_by(runs, "ndim"),
        "compute": compute,
        "latency_ms": latency["latency_ms"],
        "jitter_ms": latency["jitter_ms"],
        "rss_mb": latency["rss_mb"],
        "latency_detail": latency["detail"],
        "machine": report.machine_info(),
        "config": {"seed": options.seed, "scenarios": options.scenarios,
                   "quick": options.quick, "families": families,
                   "dt_s": generator.DT_S, "duration_s": generator.DURATION_S,
                   "robot_radius_m": generator.ROBOT_RADIUS_M,
                   "capture_radius_m": generator.CAPTURE_RADIUS_M,
                   "capture_speed_m_s": generator.CAPTURE_SPEED_M_S,
                   "control_effort": "sum over steps of |dv/dt|^2 dt, m^2/s^3",
                   **info, "total_seconds": round(time.perf_counter() - started, 1)},
        "notes": notes,
    }
    report.write_bench(options.out_dir / "bench.json", data)
    clearances = {name: [r.min_clearance_m for r in runs if r.planner == name]
                  for name in by_planner}
    report.plot_quality(by_planner, clearances, options.out_dir / "quality.png")
    return data
