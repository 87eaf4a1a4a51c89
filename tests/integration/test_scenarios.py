"""Closed-loop runs of the paper's scenarios: the relations the paper reports, as tests.

No network: the offline runner drives the real planner over the scenario files in
``apf_mav/data/scenarios``. Oscillation is measured as the error's rebound: the sum of every
increase of the robot-goal distance from one step to the next (m); a run that closes in
monotonically has 0.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apf_mav.paths import scenarios_dir
from apf_mav.scenario import Scenario, load_scenario
from apf_mav.sim.runner import run_scenario, trajectory_columns, write_outputs

# the module's fixture is built once: its tests on one xdist worker
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("test_scenarios")]

DESIGN_SUMMARY_KEYS = {
    "scenario", "planner", "duration_s", "collisions", "min_clearance_m", "captured",
    "time_to_capture_s", "final_position_error_m", "final_velocity_error_m_s",
    "final_acceleration_error_m_s2", "path_length_m", "max_speed_m_s",
}


@pytest.fixture(scope="module")
def figs() -> dict[int, object]:
    return {f: run_scenario(load_scenario(f"yin2009_fig{f}")) for f in (7, 8, 9, 10, 11)}


def error(result: object) -> np.ndarray:
    r = result
    return np.hypot(r.column("goal_x") - r.column("robot_x"),  # type: ignore[attr-defined]
                    r.column("goal_y") - r.column("robot_y"))  # type: ignore[attr-defined]


def rebound(result: object) -> float:
    return float(np.sum(np.clip(np.diff(error(result)), 0.0, None)))


def test_fig9_tracks_better_at_12s_than_figs_7_and_8(figs: dict) -> None:
    final = {f: figs[f].summary["final_position_error_m"] for f in figs}
    assert final[9] < final[7] and final[9] < final[8]
    assert final[9] < 1.5 and figs[9].summary["captured"]
    # velocity too: Fig. 7 is still swinging at 12 s
    assert figs[9].summary["final_velocity_error_m_s"] < figs[7].summary[
        "final_velocity_error_m_s"]


def test_fig7_oscillates_most_and_fig8_follows_slowly(figs: dict) -> None:
    reb = {f: rebound(figs[f]) for f in figs}
    assert reb[7] == max(reb.values()) and reb[7] > 3.0 * reb[11]
    # Fig. 8: the goal's velocity and trend (small velocity error) but far behind
    s8 = figs[8].summary
    assert s8["final_velocity_error_m_s"] < 0.3 and s8["final_position_error_m"] > 3.0
    assert reb[8] == 0.0


def test_fig10_smaller_i_follows_more_slowly_than_fig9(figs: dict) -> None:
    e9, e10 = error(figs[9]), error(figs[10])
    assert e10[-1] > 2.0 * e9[-1]
    first_within = {f: float(figs[f].column("t")[np.argmax(error(figs[f]) < 4.0)])
                    for f in (9, 10)}
    assert first_within[10] > first_within[9] + 3.0
    assert rebound(figs[10]) <= rebound(figs[9])


def test_fig11_smaller_j_k_oscillates_more_than_fig9(figs: dict) -> None:
    assert rebound(figs[11]) > 2.0 * rebound(figs[9])
    assert rebound(figs[11]) > 0.5


def test_fig12_no_collision_and_each_obstacle_repulses_at_the_papers_times() -> None:
    r = run_scenario(load_scenario("yin2009_fig12"))
    s = r.summary
    assert s["collisions"] == 0 and s["min_clearance_m"] > 0.0
    t_in = r.first_active_times()
    assert t_in[0] == pytest.approx(0.9) and t_in[1] == pytest.approx(1.8)
    t = r.column("t")
    active1 = t[r.active[:, 0]]
    assert list(np.round(active1, 1)) == [0.9]            # avoided by 1.2 s
    assert not np.any(r.active[4:6])                       # free until q6
    # then it follows the goal: within 1 m at 12 s
    assert s["final_position_error_m"] < 1.0
    assert np.array_equal(r.column("repulsing"), r.active.sum(axis=1).astype(float))


def test_fig12_with_section_31_start_obstacle1_never_repulses() -> None:
    r = run_scenario(load_scenario("yin2009_fig12_start25"))
    t_in = r.first_active_times()
    assert t_in[0] is None and t_in[1] == pytest.approx(1.8)
    assert r.summary["collisions"] == 0


def _lm_scenario(enabled: bool) -> Scenario:
    spec = load_scenario("local_minimum_fig5").spec.model_dump()
    spec["planner"]["local_minimum"]["enabled"] = enabled
    return Scenario.from_dict(spec)


def test_local_minimum_escapes_and_captures_while_plain_field_stays_trapped() -> None:
    plain = run_scenario(_lm_scenario(False))
    assert not plain.summary["captured"] and plain.summary["collisions"] == 0
    e = error(plain)
    assert e[-1] > 8.0 and abs(e[-1] - e[len(e) // 2]) < 0.1   # held behind the obstacle
    assert set(plain.modes) == {"field"}

    esc = run_scenario(_lm_scenario(True))
    s = esc.summary
    assert s["captured"] and s["collisions"] == 0 and s["final_position_error_m"] < 0.5
    modes = esc.modes
    first = {m: modes.index(m) for m in ("waiting", "escape")}
    assert 0 < first["waiting"] < first["escape"]
    t = esc.column("t")
    assert t[first["escape"]] - t[first["waiting"]] == pytest.approx(3.0, abs=0.31)  # wait_s
    assert modes[-1] == "field"                              # back on the plain field
    assert s["time_to_capture_s"] > t[len(modes) - 1 - modes[::-1].index("escape")]


def test_runs_are_deterministic() -> None:
    a = run_scenario(load_scenario("yin2009_fig12"))
    b = run_scenario(load_scenario("yin2009_fig12"))
    assert a.summary == b.summary
    np.testing.assert_array_equal(a.rows, b.rows)


@pytest.mark.parametrize("planner", ["khatib1986", "ge_cui2002"])
def test_baselines_run_on_fig12(planner: str) -> None:
    r = run_scenario(load_scenario("yin2009_fig12"), planner)
    assert r.summary["planner"] == planner
    assert np.all(np.isfinite(r.rows[:, :16]))


def test_outputs_follow_design_contracts(tmp_path: Path) -> None:
    r = run_scenario(load_scenario("yin2009_fig12"))
    paths = write_outputs(r, tmp_path / "out")
    summary = json.loads(paths["summary"].read_text())
    assert set(summary) == DESIGN_SUMMARY_KEYS
    assert summary == r.summary
    with paths["trajectory"].open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == trajectory_columns(2)
    assert rows[0][:3] == ["t", "robot_x", "robot_y"] and rows[0][-3:] == [
        "obs2_x", "obs2_y", "obs2_z"]
    assert len(rows) == 1 + 41
    np.testing.assert_array_equal(np.array(rows[1:], float), r.rows)
    assert paths["plot"].stat().st_size > 10_000
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summary_without_obstacles_and_capture_time(figs: dict) -> None:
    s = figs[9].summary
    assert s["min_clearance_m"] is None and s["collisions"] == 0
    e = error(figs[9])
    v_err = np.hypot(figs[9].column("goal_vx") - figs[9].column("robot_vx"),
                     figs[9].column("goal_vy") - figs[9].column("robot_vy"))
    ok = (e < 1.5) & (v_err < 0.5)
    k = round(s["time_to_capture_s"] / 0.3)
    assert ok[k:].all() and not ok[k - 1]
    assert s["path_length_m"] == pytest.approx(float(np.sum(np.hypot(
        np.diff(figs[9].column("robot_x")), np.diff(figs[9].column("robot_y"))))))
    assert math.isclose(s["duration_s"], 12.0)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav", "-q", "scenario", "run", *args],
                          capture_output=True, text=True, timeout=120, check=False)


def test_cli_runs_fig9(tmp_path: Path) -> None:
    out = tmp_path / "fig9"
    proc = _cli(str(scenarios_dir() / "yin2009_fig9.toml"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "captured: True" in proc.stdout
    assert {p.name for p in out.iterdir()} == {"summary.json", "trajectory.csv",
                                               "trajectory.png"}


def test_cli_bad_scenario_exits_2_with_a_clear_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration_s = 5.0\ndt_s = 0.1\n[robot]\nposition = [0.0]\n'
                   '[goal]\nmotion = "constant_acceleration"\nposition = [1.0, 2.0]\n')
    proc = _cli(str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "robot.position" in proc.stderr
    bad.write_text('name = "bad"\nduration_s = 5.0\ndt_s = 0.1\n[robot]\nposition = [0.0, 0.0]\n'
                   '[planner]\nalpha_z = 1.0\n'
                   '[goal]\nmotion = "constant_acceleration"\nposition = [1.0, 2.0]\n')
    proc = _cli(str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "alpha_z" in proc.stderr
    proc = _cli(str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "no scenario file" in proc.stderr
    assert not (tmp_path / "o").exists()


def _generated(ndim: int, shape: dict) -> Scenario:
    z = [0.0] * (ndim - 2)
    return Scenario.from_dict({
        "name": f"gen{ndim}", "ndim": ndim, "duration_s": 40.0, "dt_s": 0.1,
        "robot": {"position": [0.0, 0.2, *z], "radius_m": 0.5},
        "planner": {"model": "yin2009",
                    "vehicle": {"max_speed_m_s": 1.0, "max_accel_m_s2": 5.0}},
        "goal": {"motion": "waypoints", "waypoints": [[12.0, 0.0, *z]], "speed_m_s": 1.0},
        "obstacles": [{"id": "o", "motion": "circle", "center": [6.0, 0.0, *z],
                       "radius_m": 0.5, "angular_rate_rad_s": 0.2, "shape": shape}]})


@pytest.mark.parametrize("ndim", [2, 3])
@pytest.mark.parametrize("shape", [
    {"type": "sphere", "radius": 1.0},
    {"type": "polygon", "vertices": [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]},
])
def test_generated_scenarios_in_2d_and_3d_with_spheres_and_polygons(ndim: int,
                                                                    shape: dict) -> None:
    r = run_scenario(_generated(ndim, shape))
    assert r.columns == trajectory_columns(1) and len(r.rows) == 401
    assert np.all(np.isfinite(r.rows))
    if ndim == 2:
        assert np.all(r.column("robot_z") == 0.0) and np.all(r.column("obs1_z") == 0.0)
    s = r.summary
    assert s["collisions"] == 0 and s["min_clearance_m"] > 0.0
    assert np.any(r.active[:, 0])
    assert s["max_speed_m_s"] <= 1.0 + 1e-9
    # the flat face of the square traps the robot (waiting, escape); the sphere does not
    assert s["captured"] and (("escape" in r.modes) == (shape["type"] == "polygon"))


def test_cli_planner_override_in_process(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from apf_mav.cli import main

    rc = main(["-q", "scenario", "run", "yin2009_fig9", "--out", str(tmp_path / "o"),
               "--planner", "ge_cui2002"])
    assert rc == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["planner"] == "ge_cui2002" and summary["scenario"] == "yin2009_fig9"
    assert "yin2009_fig9 with ge_cui2002" in capsys.readouterr().out
