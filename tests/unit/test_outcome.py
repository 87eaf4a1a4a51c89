"""One outcome definition: hand-computed cases, and the three scorers agree on one run.

The offline runner (``apf_mav.sim.runner``), the SITL world's referee (``sitl.monitor``)
and the benchmark (``apf_mav.bench``) all score with ``apf_mav.outcome``; the last test
flies one run and scores its trajectory through all three.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.outcome import (
    CONTACT_CLEARANCE_M,
    SUMMARY_KEYS,
    ObstacleShapes,
    OutcomeTracker,
    Trajectory,
    clearance_rows,
    in_contact,
    polygon_signed_distance,
    summarize,
    trajectory_columns,
)
from apf_mav.scenario import Scenario

pytestmark = pytest.mark.unit


def _traj(t: list[float], x: list[float], vx: list[float], clear: list[float],
          goal_x: float = 2.0, goal_ax: float = 0.0) -> Trajectory:
    k = len(t)
    z = np.zeros(k)
    return Trajectory(np.array(t), np.stack([np.array(x), z], 1), np.stack([np.array(vx), z], 1),
                      np.tile([goal_x, 0.0], (k, 1)), np.zeros((k, 2)),
                      np.tile([goal_ax, 0.0], (k, 1)), np.array(clear))


def test_touching_is_contact_and_inf_is_not() -> None:
    assert CONTACT_CLEARANCE_M == 0.0
    assert in_contact(0.0) and in_contact(-1e-12) and not in_contact(1e-12)
    assert not in_contact(math.inf)
    out = summarize(_traj([0, 1, 2], [0, 1, 2], [1, 1, 0], [0.3, 0.0, math.inf]), 0.5, 0.5)
    assert out.collisions == 1 and out.min_clearance_m == 0.0


def test_no_obstacle_means_no_clearance_and_no_collision() -> None:
    out = summarize(_traj([0, 1], [0, 1], [1, 1], [math.inf, math.inf]), 0.5, 0.5)
    assert out.min_clearance_m is None and out.collisions == 0


def test_capture_is_strict_and_held_to_the_end() -> None:
    # errors: position |2 - x|, velocity |vx|; radius 0.5, speed 0.5 (both strict)
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    x = [0.0, 1.6, 1.6, 1.9, 2.0]
    vx = [1.0, 0.4, 0.5, 0.1, 0.0]       # t=2: speed error exactly 0.5, not captured
    out = summarize(_traj(t, x, vx, [1.0] * 5), 0.5, 0.5)
    assert out.captured and out.time_to_capture_s == 3.0
    # position error exactly at the radius is not captured either
    out = summarize(_traj([0.0, 1.0], [1.5, 1.5], [0.0, 0.0], [1.0, 1.0]), 0.5, 0.5)
    assert not out.captured and out.time_to_capture_s is None


def test_final_acceleration_is_the_realised_backward_difference() -> None:
    # v goes 1 -> 0.2 over the last 0.5 s: a = -1.6; goal accelerating at +0.4: error 2.0
    out = summarize(_traj([0.0, 1.0, 1.5], [0.0, 1.0, 1.3], [1.0, 1.0, 0.2], [1.0] * 3,
                          goal_ax=0.4), 0.5, 0.5)
    assert out.final_acceleration_error_m_s2 == pytest.approx(2.0)
    # effort: (0.8)^2 / 0.5 = 1.28; path 1.3; max speed 1
    assert out.control_effort == pytest.approx(1.28)
    assert out.path_length_m == pytest.approx(1.3) and out.max_speed_m_s == 1.0
    one = summarize(_traj([0.0], [0.0], [0.0], [1.0]), 0.5, 0.5)
    assert one.final_acceleration_error_m_s2 is None


def test_row_by_row_equals_one_block() -> None:
    rng = np.random.default_rng(4)
    k = 60
    t = np.cumsum(rng.uniform(0.05, 0.2, k))
    traj = Trajectory(t, rng.normal(size=(k, 3)), rng.normal(size=(k, 3)),
                      rng.normal(size=(k, 3)) * 0.1, rng.normal(size=(k, 3)) * 0.1,
                      rng.normal(size=(k, 3)), rng.uniform(-0.2, 2.0, k))
    whole = summarize(traj, 1.5, 1.5)
    for cut in (1, 7, 59):
        tracker = OutcomeTracker(1.5, 1.5)
        for lo, hi in ((0, cut), (cut, k)):
            tracker.extend(Trajectory(*(np.asarray(a)[lo:hi] for a in (
                traj.t_s, traj.robot_pos_m, traj.robot_vel_m_s, traj.goal_pos_m,
                traj.goal_vel_m_s, traj.goal_acc_m_s2, traj.clearance_m))))
        part = tracker.outcome()
        for field in ("collisions", "captured", "time_to_capture_s", "steps"):
            assert getattr(part, field) == getattr(whole, field)
        for field in ("path_length_m", "control_effort", "max_speed_m_s", "min_clearance_m",
                      "final_acceleration_error_m_s2"):
            assert getattr(part, field) == pytest.approx(getattr(whole, field), rel=1e-12)
    single = OutcomeTracker(1.5, 1.5)
    for i in range(k):
        single.add(t[i], traj.robot_pos_m[i], traj.robot_vel_m_s[i], traj.goal_pos_m[i],
                   traj.goal_vel_m_s[i], traj.goal_acc_m_s2[i], float(traj.clearance_m[i]))
    assert single.outcome().collisions == whole.collisions
    assert single.outcome().path_length_m == pytest.approx(whole.path_length_m)


def test_clearance_rows_spheres_and_prisms() -> None:
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    shapes = ObstacleShapes(np.array([1.0, 0.0]), (None, square))
    q = np.array([[0.0, 0.0, 0.0], [13.0, 0.0, -7.0]])
    obs = np.array([[[3.0, 4.0, 0.0], [10.0, 0.0, 0.0]],
                    [[3.0, 4.0, 0.0], [10.0, 0.0, 0.0]]])
    c = clearance_rows(q, 0.5, obs, shapes)
    # |(3,4,0)| - 1 - 0.5 = 3.5; the square at 10 has its near edge at x = 9: 9 - 0.5
    assert c[0] == pytest.approx([3.5, 8.5])
    assert c[1, 1] == pytest.approx(13.0 - 11.0 - 0.5)      # the height does not matter
    inside = polygon_signed_distance(np.array([[0.25, 0.0]]), square)
    assert inside[0] == pytest.approx(-0.75)


def test_one_header() -> None:
    from apf_mav.sim import runner

    assert runner.BASE_COLUMNS == trajectory_columns(0)
    assert trajectory_columns(2)[-3:] == ("obs2_x", "obs2_y", "obs2_z")


def _unavoidable() -> Scenario:
    # a 1 m sphere crossing the robot's start at 6 m/s (no planner can get away in time),
    # a still square beside the goal, a goal 3 m away: contact rows, then a capture
    return Scenario.from_dict({
        "name": "three_scorers", "ndim": 2, "duration_s": 12.0, "dt_s": 0.1,
        "capture_radius_m": 0.5, "capture_speed_m_s": 0.5,
        "robot": {"position": [0.0, 0.0], "radius_m": 0.5},
        # the filter off: this run is about scoring contact, and the crosser is outside the
        # filter's assumptions anyway (faster than the robot)
        "planner": {"model": "ge_cui2002", "safety": {"mode": "off"},
                    "vehicle": {"max_speed_m_s": 2.0, "max_accel_m_s2": 2.0}},
        "goal": {"motion": "constant_acceleration", "position": [3.0, 0.0]},
        "obstacles": [
            {"id": "fast", "motion": "constant_acceleration", "position": [0.0, -6.0],
             "velocity": [0.0, 6.0], "shape": {"type": "sphere", "radius": 1.0}},
            {"id": "box", "motion": "constant_acceleration", "position": [3.0, 3.0],
             "shape": {"type": "polygon",
                       "vertices": [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]}}]})


def test_runner_monitor_and_bench_agree_on_one_trajectory() -> None:
    from apf_mav.bench.metrics import RunMetrics
    from apf_mav.bench.modes import ExactRunner
    from apf_mav.sim.runner import run_scenario
    from sitl.monitor import Monitor, TruthSample, VehiclePlan

    scen = _unavoidable()
    result = run_scenario(scen)
    runner_summary = result.summary
    assert runner_summary["collisions"] > 0 and runner_summary["captured"]

    # the world's referee, fed the runner's true states row by row
    mon = Monitor(scen, [VehiclePlan("v", np.zeros(2), scen.goal, 0.5)])
    z = np.zeros(1)
    for row in result.rows:
        d = dict(zip(result.columns, row, strict=True))
        mon.step(d["t"], {"v": TruthSample(np.array([d["robot_x"], d["robot_y"], 0.0]),
                                           np.array([d["robot_vx"], d["robot_vy"], 0.0]),
                                           np.concatenate([np.zeros(2), z]))})
    world_summary = mon.summary(runner_summary["planner"], runner_summary["duration_s"])
    assert mon.trajectory_header() == list(result.columns)

    # the benchmark's record of the same scenario in its exact mode
    bench = ExactRunner().run(scen, seed=0)
    record = RunMetrics.of(bench, scenario=scen.name, planner="ge_cui2002", mode="exact",
                           family="hand", ndim=2, assumptions_hold=False, violations=("fast",))

    assert set(runner_summary) == set(world_summary) == set(SUMMARY_KEYS)
    for key in SUMMARY_KEYS:
        a, b = runner_summary[key], world_summary[key]
        c = bench.summary(scen.name, "ge_cui2002")[key]
        if isinstance(a, float):
            assert b == pytest.approx(a, abs=1e-9) and c == pytest.approx(a, abs=1e-9), key
        else:
            assert a == b == c, key
    assert record.collisions == runner_summary["collisions"]
    assert record.captured == runner_summary["captured"] and not record.success
    # the monitor's own per-step contact flag follows the same rule
    clear = result.column("min_clearance_m")
    assert int(np.count_nonzero(clear <= 0.0)) == world_summary["collisions"]
