"""Per-run metrics, and their aggregation per planner.

A run is scored by :mod:`apf_mav.outcome` (the one definition of collisions, capture and
the final errors, shared with the offline runner and the SITL world); :class:`RunMetrics`
adds what the benchmark groups by: the mode, the family, the dimension and whether the
safety filter's assumptions hold in that scenario (:mod:`apf_mav.bench.assumptions`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apf_mav.outcome import Outcome


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """What one (scenario, planner, mode) run scored."""

    scenario: str
    planner: str
    mode: str
    family: str
    ndim: int
    assumptions_hold: bool
    violations: tuple[str, ...]
    collisions: int
    min_clearance_m: float
    captured: bool
    time_to_capture_s: float | None
    final_velocity_error_m_s: float
    final_acceleration_error_m_s2: float
    path_length_m: float
    control_effort: float

    @property
    def success(self) -> bool:
        return self.captured and self.collisions == 0

    @classmethod
    def of(cls, outcome: Outcome, *, scenario: str, planner: str, mode: str, family: str,
           ndim: int, assumptions_hold: bool, violations: tuple[str, ...]) -> RunMetrics:
        """The benchmark's record of an :class:`apf_mav.outcome.Outcome`."""
        return cls(scenario=scenario, planner=planner, mode=mode, family=family, ndim=ndim,
                   assumptions_hold=assumptions_hold, violations=violations,
                   collisions=outcome.collisions,
                   min_clearance_m=(math.inf if outcome.min_clearance_m is None
                                    else outcome.min_clearance_m),
                   captured=outcome.captured, time_to_capture_s=outcome.time_to_capture_s,
                   final_velocity_error_m_s=_f(outcome.final_velocity_error_m_s),
                   final_acceleration_error_m_s2=_f(outcome.final_acceleration_error_m_s2),
                   path_length_m=outcome.path_length_m, control_effort=outcome.control_effort)


def _f(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _median(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(vals)) if vals else None


def aggregate(runs: Sequence[RunMetrics]) -> dict[str, float | int | None]:
    """The per-planner quality block of bench.json from that planner's runs.

    Clearances are over all runs (a run without obstacles in reach has a large finite
    clearance; an infinite one, no obstacle at all, is left out of the percentiles);
    the capture time is the median over the captured runs only (``None`` if none). The
    ``assumed_*`` keys are over the runs whose scenario lies inside the safety filter's
    assumptions (``None`` rates when there is none).
    """
    if not runs:
        raise ValueError("aggregate needs at least one run")
    clear = [r.min_clearance_m for r in runs if math.isfinite(r.min_clearance_m)]
    assumed = [r for r in runs if r.assumptions_hold]
    others = [r for r in runs if not r.assumptions_hold]
    return {
        "success_rate": sum(r.success for r in runs) / len(runs),
        "collision_rate": sum(r.collisions > 0 for r in runs) / len(runs),
        "min_clearance_m_median": _median(clear),
        "min_clearance_m_p5": float(np.percentile(clear, 5)) if clear else None,
        "time_to_capture_s_median": _median([r.time_to_capture_s for r in runs
                                             if r.time_to_capture_s is not None]),
        "final_velocity_error_m_s_median": _median([r.final_velocity_error_m_s for r in runs]),
        "final_acceleration_error_m_s2_median": _median(
            [r.final_acceleration_error_m_s2 for r in runs]),
        "path_length_m_median": _median([r.path_length_m for r in runs]),
        "control_effort_median": _median([r.control_effort for r in runs]),
        "n_runs": len(runs),
        "collision_runs": sum(r.collisions > 0 for r in runs),
        "assumed_runs": len(assumed),
        "assumed_collision_runs": sum(r.collisions > 0 for r in assumed),
        "assumed_collision_rate": (sum(r.collisions > 0 for r in assumed) / len(assumed)
                                   if assumed else None),
        "assumed_success_rate": (sum(r.success for r in assumed) / len(assumed)
                                 if assumed else None),
        "violated_collision_rate": (sum(r.collisions > 0 for r in others) / len(others)
                                    if others else None),
    }
