"""Seeded generator of the benchmark's scenarios.

Every scenario is a plain dict in the scenario file layout (see ``apf_mav.scenario``), so
``Scenario.from_dict`` validates it exactly as it validates a TOML file. Scenario ``k`` of a
suite with seed ``s`` belongs to family ``FAMILIES[k % len(FAMILIES)]``
(:mod:`apf_mav.bench.families`) and is drawn from ``numpy.random.default_rng([s, k])``
alone: the quick suite (the first N) is a prefix of the full one, covers every family, and
every planner runs the very same worlds.

Two suites: the **reported** one (seed :data:`REPORTED_SEED`, what ``apf-mav bench``
measures) and the **tuning** one (seed :data:`TUNING_SEED`, what ``apf-mav bench --tune``
chooses gains on). They share the families but no scenario (their random streams differ).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_mav.bench.families import FAMILIES, FAMILY_NAMES
from apf_mav.bench.worlds import (
    CAPTURE_RADIUS_M,
    CAPTURE_SPEED_M_S,
    DT_S,
    DURATION_S,
    KINDS,
    MAX_ACCEL_M_S2,
    MAX_SPEED_M_S,
    ROBOT_RADIUS_M,
    lst,
    robot_start,
)

REPORTED_SEED = 2009
TUNING_SEED = 1001


@dataclass(frozen=True, slots=True)
class SuiteSpec:
    """Which scenarios to generate: ``count`` scenarios from ``seed``."""

    seed: int
    count: int


def generate_suite(spec: SuiteSpec) -> list[dict[str, Any]]:
    """The ``spec.count`` scenario dicts of the suite ``spec.seed`` (index order)."""
    return [generate_scenario(spec.seed, k) for k in range(spec.count)]


def family_of(index: int) -> str:
    """The family of scenario ``index`` (of any suite)."""
    return FAMILIES[index % len(FAMILIES)].name


def generate_scenario(seed: int, index: int) -> dict[str, Any]:
    """Scenario ``index`` of suite ``seed``: a dict for ``Scenario.from_dict``.

    The planner table holds only ``model = "yin2009"``; the benchmark replaces it with
    each planner's own table before running. Private keys (``_family`` and the obstacles'
    ``_kind`` tags) are dropped by :func:`strip_private`.
    """
    family = FAMILIES[index % len(FAMILIES)]
    rng = np.random.default_rng([seed, index])
    ndim = 3 if rng.random() < family.share_3d else 2
    robot = robot_start(ndim)
    goal, obstacles = family.build(rng, robot)
    return {
        "name": f"bench_s{seed}_{index:04d}",
        "description": f"generated: {family.name}, {ndim}-D, {len(obstacles)} obstacle(s)",
        "_family": family.name,
        "ndim": ndim,
        "duration_s": DURATION_S,
        "dt_s": DT_S,
        "capture_radius_m": CAPTURE_RADIUS_M,
        "capture_speed_m_s": CAPTURE_SPEED_M_S,
        "robot": {"position": lst(robot), "velocity": lst(np.zeros(ndim)),
                  "radius_m": ROBOT_RADIUS_M},
        "planner": {"model": "yin2009"},
        "goal": goal,
        "obstacles": obstacles,
    }


def scenario_family(scenario: dict[str, Any]) -> str:
    """The family of a generated scenario (``circle``, ``wall``, ...)."""
    return str(scenario["_family"])


def strip_private(scenario: dict[str, Any], planner: dict[str, Any]) -> dict[str, Any]:
    """A copy ready for ``Scenario.from_dict``: private ``_`` keys dropped, planner set."""
    out = {k: v for k, v in scenario.items() if not k.startswith("_")}
    out["obstacles"] = [{k: v for k, v in o.items() if not k.startswith("_")}
                        for o in scenario["obstacles"]]
    out["planner"] = dict(planner)
    return out


__all__ = ["CAPTURE_RADIUS_M", "CAPTURE_SPEED_M_S", "DT_S", "DURATION_S", "FAMILY_NAMES",
           "KINDS", "MAX_ACCEL_M_S2", "MAX_SPEED_M_S", "REPORTED_SEED", "ROBOT_RADIUS_M",
           "TUNING_SEED", "SuiteSpec", "family_of", "generate_scenario", "generate_suite",
           "scenario_family", "strip_private"]
