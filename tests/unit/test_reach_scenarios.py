"""Issue 10's failure kinds, one shipped scenario file each (``apf_mav/data/scenarios/
reach_*.toml``): each captures with no collision, with the safety filter on, and fails
(no capture) with the option that solves it turned off, so the file shows that option at
work. Run through the same loader and runner as ``apf-mav scenario run NAME``."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest

from apf_mav.scenario import Scenario, load_scenario
from apf_mav.sim.runner import planner_config, run_scenario

pytestmark = pytest.mark.unit

#: scenario -> the [planner] keys that turn its solving option(s) off
SOLVED_BY: dict[str, dict[str, dict[str, object]]] = {
    "reach_wall": {"goal_scaling": {"enabled": False}, "subgoal": {"enabled": False}},
    "reach_cup": {"subgoal": {"enabled": False}},
    "reach_goal_behind": {"goal_scaling": {"enabled": False}},
    "reach_weave": {"scheme": {"goal_accel_feedforward": False}},
}


def without(scen: Scenario, off: dict[str, dict[str, object]]) -> Scenario:
    raw = copy.deepcopy(scen.spec.model_dump(exclude_none=True))
    for section, keys in off.items():
        raw["planner"].setdefault(section, {}).update(keys)
    return Scenario.from_dict(raw)


@pytest.mark.parametrize("name", sorted(SOLVED_BY))
def test_each_failure_kind_is_solved_with_the_filter_on(name: str) -> None:
    scen = load_scenario(name)
    assert planner_config(scen).safety.mode == "cbf"
    result = run_scenario(scen)
    assert result.summary["captured"] and result.summary["collisions"] == 0, result.summary
    off = run_scenario(without(scen, SOLVED_BY[name]))
    assert not off.summary["captured"], off.summary


def test_apf_mav_scenario_run_by_name(tmp_path: Path) -> None:
    out = tmp_path / "cup"
    subprocess.run([sys.executable, "-m", "apf_mav", "scenario", "run", "reach_cup",
                    "--out", str(out)], check=True, capture_output=True, timeout=300)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["captured"] and summary["collisions"] == 0
