"""The parameter search behind :mod:`apf_mav.bench.params` (``apf-mav bench --tune``).

Each planner gets the same treatment: a small grid over its own gains, evaluated on a
tuning suite (seed :data:`TUNE_SEED`, disjoint from the evaluation suite), the winner by
success rate, then the lower collision rate, then the lower median capture time. The
grids scale the planner's defaults (the paper's values for ``yin2009``; the baselines'
published-style defaults in ``apf_mav.core.params``), so no planner is searched more
finely than another. Writes ``DIR/tune.json`` with every grid point's score.
"""

from __future__ import annotations

import itertools
import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from apf_mav.bench import orca, quality
from apf_mav.bench.families import FAMILIES
from apf_mav.bench.generator import TUNING_SEED
from apf_mav.bench.params import ORCA, PLANNER_TABLES

log = logging.getLogger(__name__)

#: The tuning suite: its own seed (never the reported suite's), every family.
TUNE_SEED = TUNING_SEED
TUNE_SCENARIOS = 3 * len(FAMILIES)
ATT_SCALES = (0.5, 1.0, 2.0, 4.0)
REP_SCALES = (1.0, 2.0, 4.0)
RHOS = (3.0, 5.0)

# model -> (attraction keys, repulsion keys, influence-range key) of its [planner.<model>]
_GROUPS = {
    "yin2009": (("alpha_q", "alpha_v", "alpha_a"), ("eta_1", "eta_2", "eta_3"), "rho_0"),
    "ge_cui2002": (("alpha_p", "alpha_v"), ("eta",), "rho_0"),
    "khatib1986": (("xi",), ("eta",), "rho_0"),
}


def apf_grid(name: str) -> Iterator[dict[str, Any]]:
    """Attraction gains x {0.5, 1, 2, 4}, repulsion gains x {1, 2, 4}, rho_0 in {3, 5} m."""
    base = PLANNER_TABLES[name]
    att, rep, rho = _GROUPS[name]
    start = _section_values(base, name)
    for s_att, s_rep, rho_0 in itertools.product(ATT_SCALES, REP_SCALES, RHOS):
        gains = {key: round(start[key] * s_att, 6) for key in att}
        gains |= {key: round(start[key] * s_rep, 6) for key in rep}
        yield _with_section(base, name, {**gains, rho: rho_0})


def refine_grid(name: str, best: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """Round 2: the round-1 winner's attraction and repulsion gains x {0.5, 1, 2}."""
    att, rep, _ = _GROUPS[name]
    start = _section_values(best, name)
    for s_att, s_rep in itertools.product((0.5, 1.0, 2.0), (0.5, 1.0, 2.0)):
        gains = {key: round(start[key] * s_att, 6) for key in att}
        gains |= {key: round(start[key] * s_rep, 6) for key in rep}
        yield _with_section(best, name, gains)


def orca_grid() -> Iterator[dict[str, Any]]:
    """Pursuit gain, time horizon and radius margin, three values each."""
    for k_p, tau, margin in itertools.product((0.5, 1.0, 2.0), (1.0, 2.0, 4.0),
                                              (0.1, 0.3, 0.6)):
        yield {**ORCA, "k_p_per_s": k_p, "time_horizon_s": tau, "safety_margin_m": margin}


def _section_values(table: dict[str, Any], model: str) -> dict[str, Any]:
    """The resolved ``[planner.<model>]`` values of a planner table (preset applied)."""
    from apf_mav.core.params import PlannerConfig

    return dict(PlannerConfig.from_mapping(table).to_mapping()[model])


def _with_section(table: dict[str, Any], model: str, values: dict[str, Any]) -> dict[str, Any]:
    return {**table, model: {**table.get(model, {}), **values}}


def score(block: dict[str, Any]) -> tuple[float, float, float]:
    """Sort key, larger is better: success, fewer collisions, faster capture."""
    t_cap = block["time_to_capture_s_median"]
    return (block["success_rate"], -block["collision_rate"],
            -(t_cap if t_cap is not None else 1e9))


def _search(name: str, grid: list[dict[str, Any]], count: int,
            workers: int) -> list[dict[str, Any]]:
    """Every grid point's quality on the tuning suite, best first."""
    jobs = []
    for k, settings in enumerate(grid):
        jobs += [(k, j) for j in quality.jobs_for(TUNE_SEED, range(count), {name: settings})]
    runs = quality.run_jobs([j for _, j in jobs], workers)
    scored = []
    for k, settings in enumerate(grid):
        mine = [r for (kk, _), r in zip(jobs, runs, strict=True) if kk == k]
        scored.append({"settings": settings,
                       "quality": quality.aggregate_by_planner(mine)[name]})
    scored.sort(key=lambda s: score(s["quality"]), reverse=True)
    return scored


def run_tuning(out_dir: Path, quick: bool = False, workers: int | None = None) -> int:
    """Round 1 (coarse grid) and round 2 (refined around the winner) for every planner.

    Round 1 is read back from ``DIR/tune.json`` when it is there (same seed and size), so
    an interrupted search resumes with round 2. Writes ``tune.json``; prints the winners.
    """
    count = len(FAMILIES) if quick else TUNE_SCENARIOS
    n_workers = workers or quality.default_workers()
    path = out_dir / "tune.json"
    previous: dict[str, Any] = {}
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        if old.get("seed") == TUNE_SEED and old.get("scenarios") == count:
            previous = old.get("results", {})
    names = [*quality.APF_PLANNERS, *(["orca"] if orca.available()[0] else [])]
    results: dict[str, Any] = {}
    for name in names:
        if name in previous and "grid" in previous[name]:
            round1 = previous[name]["grid"]
        else:
            grid = list(apf_grid(name)) if name != "orca" else list(orca_grid())
            round1 = _search(name, grid, count, n_workers)
        entry: dict[str, Any] = {"grid": round1, "best": round1[0]}
        if name != "orca":
            seen = {json.dumps(g["settings"], sort_keys=True) for g in round1}
            grid2 = [g for g in refine_grid(name, round1[0]["settings"])
                     if json.dumps(g, sort_keys=True) not in seen]
            round2 = _search(name, grid2, count, n_workers)
            entry["refine"] = round2
            both = sorted([*round1, *round2], key=lambda s: score(s["quality"]), reverse=True)
            entry["best"] = both[0]
        results[name] = entry
        best = entry["best"]
        log.info("tune %s: best %s", name, best["settings"])
        print(f"{name}: {json.dumps(best['settings'])} "
              f"success={best['quality']['success_rate']:.3f} "
              f"collision={best['quality']['collision_rate']:.3f}")
        path.write_text(json.dumps({"seed": TUNE_SEED, "scenarios": count,
                                    "results": {**previous, **results}}, indent=1) + "\n",
                        encoding="utf-8")
    return 0
