"""The benchmark's extra motions: piecewise acceleration (closed form) and chasers."""

from __future__ import annotations

import numpy as np
import pytest

from apf_mav.scenario import Scenario, ScenarioError
from apf_mav.sim.obstacles import SUBSTEP_S, ObstacleStates

pytestmark = pytest.mark.unit


def scenario(obstacles: list[dict], goal: dict | None = None, ndim: int = 2) -> Scenario:
    z = [0.0] * ndim
    return Scenario.from_dict({
        "name": "motions", "ndim": ndim, "duration_s": 10.0, "dt_s": 0.1,
        "robot": {"position": z, "radius_m": 0.5},
        "goal": goal or {"motion": "constant_acceleration", "position": [10.0, *z[1:]]},
        "obstacles": obstacles})


def test_piecewise_acceleration_closed_form() -> None:
    # from (1, 0) at (0, 1) m/s: +2 m/s^2 in x for 1 s, then -1 in x for 2 s, then coast
    goal = {"motion": "piecewise_acceleration", "position": [1.0, 0.0], "velocity": [0.0, 1.0],
            "segments": [{"duration_s": 1.0, "acceleration": [2.0, 0.0]},
                         {"duration_s": 2.0, "acceleration": [-1.0, 0.0]}]}
    m = scenario([], goal).goal
    k = m.at(0.5)
    assert k.pos == pytest.approx([1.25, 0.5]) and k.vel == pytest.approx([1.0, 1.0])
    assert k.acc == pytest.approx([2.0, 0.0])
    # t = 1: x = 2, vx = 2; t = 2.5: x = 2 + 2 * 1.5 - 0.5 * 1.5^2 = 3.875, vx = 0.5
    k = m.at(2.5)
    assert k.pos == pytest.approx([3.875, 2.5]) and k.vel == pytest.approx([0.5, 1.0])
    assert k.acc == pytest.approx([-1.0, 0.0])
    # after the last segment (t = 3: x = 4, vx = 0) it coasts at (0, 1)
    k = m.at(5.0)
    assert k.pos == pytest.approx([4.0, 5.0]) and k.vel == pytest.approx([0.0, 1.0])
    assert k.acc == pytest.approx([0.0, 0.0])


def _chaser(pos: list[float], vel: list[float] | None = None, vmax: float = 2.0,
            amax: float = 1.5) -> dict:
    out = {"id": "c", "motion": "chaser", "position": pos, "max_speed_m_s": vmax,
           "max_accel_m_s2": amax, "shape": {"type": "sphere", "radius": 0.5}}
    if vel is not None:
        out["velocity"] = vel
    return out


def test_chaser_accelerates_straight_at_a_still_robot() -> None:
    # from rest 10 m away on the x axis: |a| = A_o along -x until it reaches v_max
    scen = scenario([_chaser([10.0, 0.0], amax=1.5)])
    assert scen.reactive
    states = ObstacleStates(scen)
    robot = np.zeros(2)
    k0 = states.at(0.0, robot)[0]
    assert k0.pos == pytest.approx([10.0, 0.0]) and k0.acc == pytest.approx([-1.5, 0.0])
    k = states.at(1.0, robot)[0]
    # x = 10 - 1.5 / 2, v = -1.5 (exact under constant acceleration)
    assert k.pos == pytest.approx([9.25, 0.0]) and k.vel == pytest.approx([-1.5, 0.0])
    k = states.at(3.0, robot)[0]
    assert np.linalg.norm(k.vel) == pytest.approx(2.0)           # capped at v_max
    assert k.pos[1] == pytest.approx(0.0)


def test_chaser_bounds_hold_while_it_turns_after_a_moving_robot() -> None:
    scen = scenario([_chaser([0.0, 8.0], vel=[1.0, 0.0], vmax=2.5, amax=1.2)])
    states = ObstacleStates(scen)
    prev = states.at(0.0, np.zeros(2))[0]
    gaps = []
    for step in range(1, 200):
        t = 0.05 * step
        robot = np.array([0.5 * t, 0.0])                         # robot flees along x
        k = states.at(t, robot)[0]
        assert np.linalg.norm(k.vel) <= 2.5 + 1e-9
        assert np.linalg.norm(k.acc) <= 1.2 + 1e-9
        # the realised acceleration over the step is bounded too
        assert np.linalg.norm(k.vel - prev.vel) / 0.05 <= 1.2 + 1e-9
        gaps.append(float(np.linalg.norm(k.pos - robot)))
        prev = k
    assert gaps[-1] < 2.0 < gaps[0]                               # it caught up


def test_chaser_is_deterministic_and_goes_forward_only() -> None:
    scen = scenario([_chaser([5.0, 5.0])])
    runs = []
    for _ in range(2):
        states = ObstacleStates(scen)
        runs.append([states.at(0.1 * i, np.array([0.1 * i, 0.0]))[0].pos for i in range(30)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    with pytest.raises(ValueError, match="forward"):
        states.at(0.5, np.zeros(2))
    assert SUBSTEP_S > 0.0


def test_chaser_has_no_at_and_is_refused_as_a_goal_or_too_fast() -> None:
    scen = scenario([_chaser([5.0, 5.0])])
    with pytest.raises(ScenarioError, match="ObstacleStates"):
        scen.obstacles[0].motion.at(1.0)
    with pytest.raises(ScenarioError, match="goal"):
        scenario([], goal={"motion": "chaser", "position": [1.0, 1.0], "max_speed_m_s": 1.0,
                           "max_accel_m_s2": 1.0})
    with pytest.raises(ScenarioError, match="faster than its max_speed_m_s"):
        scenario([_chaser([5.0, 5.0], vel=[3.0, 0.0], vmax=2.0)])


def test_the_runner_flies_chasers_and_the_world_refuses_them() -> None:
    from apf_mav.sim.runner import run_scenario
    from sitl.monitor import Monitor, VehiclePlan

    scen = scenario([_chaser([6.0, 6.0], vmax=1.5, amax=1.0)])
    r = run_scenario(scen)
    ox, oy = r.column("obs1_x"), r.column("obs1_y")
    # it moves, towards where the robot is
    gap = np.hypot(ox - r.column("robot_x"), oy - r.column("robot_y"))
    assert gap[10] < gap[0] and np.all(np.isfinite(r.rows[:, :16]))
    with pytest.raises(ValueError, match="chaser"):
        Monitor(scen, [VehiclePlan("v", np.zeros(2), scen.goal, 0.5)])


def test_a_chaser_gives_up_after_chase_s_and_brakes_to_rest() -> None:
    spec = _chaser([10.0, 0.0], vmax=2.0, amax=1.0)
    spec["chase_s"] = 3.0
    states = ObstacleStates(scenario([spec]))
    robot = np.zeros(2)
    # 3 s at 1 m/s^2 towards the robot: v = -2 (capped at 2 m/s after 2 s)
    assert states.at(3.0, robot)[0].vel == pytest.approx([-2.0, 0.0])
    # then it brakes at 1 m/s^2: at rest 2 s later, and stays there
    k5 = states.at(5.0, robot)[0]
    assert k5.vel == pytest.approx([0.0, 0.0], abs=1e-9)
    assert states.at(9.0, robot)[0].pos == pytest.approx(k5.pos)
