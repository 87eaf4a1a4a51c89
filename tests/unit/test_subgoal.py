"""Traps and walls (``[planner.subgoal]``): the cup and the long wall closed loop, the
search's hand cases, and the termination rules (a stalled robot gives up within the
stated bound, an enclosed goal yields no subgoal, fast obstacles stay out of the map)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.params import PlannerConfig, PlannerConfigError
from apf_mav.core.planner import Planner
from apf_mav.core.reach_config import SubgoalConfig
from apf_mav.core.subgoal import SubgoalPlanner
from apf_mav.core.types import Obstacles, RobotState, TargetState
from apf_mav.core.visibility import blocked, blocked_by, build_map, shortest_path

pytestmark = pytest.mark.unit


def rect(cx: float, cy: float, hx: float, hy: float) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned rectangle: its origin (centre) and its vertices relative to it."""
    return (np.array([cx, cy]),
            np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]], dtype=float))


def polygons(parts: list[tuple[np.ndarray, np.ndarray]]) -> Obstacles:
    pos = np.array([p for p, _ in parts])
    zeros = np.zeros_like(pos)
    return Obstacles(pos, zeros, zeros.copy(), np.zeros(len(parts)),
                     tuple(v for _, v in parts))


#: A cup open toward the robot (at the origin): bottom at x = 8, sides from x = 5 to 8,
#: 4 m wide inside; the goal 4 m behind the bottom (the benchmark's cup family).
CUP = polygons([rect(8.25, 0.0, 0.25, 2.5), rect(6.5, 2.25, 2.0, 0.25),
                rect(6.5, -2.25, 2.0, 0.25)])
CUP_GOAL = np.array([12.25, 0.0])
#: A wall 12 m long across the path, the goal 5 m behind it.
WALL = polygons([rect(6.0, 1.5, 0.3, 6.0)])
WALL_GOAL = np.array([11.3, 0.0])


def fly(obstacles: Obstacles, goal: np.ndarray, subgoal: bool, seconds: float = 25.0,
        **sub: object) -> tuple[float, float, set[str], Planner]:
    """The benchmark's vehicle and gains (bench_tuned_yin2009 on mass 10, 4 m/s,
    4 m/s^2, R_rob 0.5), the goal scaling on, the default monitor and safety filter, the
    kinematic process at dt = 0.1. Returns the final goal distance, the smallest
    clearance, the modes seen and the planner."""
    cfg = PlannerConfig.from_mapping({
        "preset": "bench_tuned_yin2009",
        "vehicle": {"max_speed_m_s": 4.0, "max_accel_m_s2": 4.0, "robot_radius_m": 0.5},
        "goal_scaling": {"enabled": True, "distance_m": 4.0},
        "subgoal": {"enabled": subgoal, **sub}})
    planner, dt = Planner(cfg, 2), 0.1
    q, v, clear = np.zeros(2), np.zeros(2), math.inf
    modes: set[str] = set()
    still = TargetState(goal, np.zeros(2), np.zeros(2))
    for k in range(round(seconds / dt) + 1):
        s = planner.step(RobotState(q, v), still, obstacles, k * dt, dt)
        clear, modes = min(clear, s.min_clearance_m), modes | {s.mode}
        q, v = q + s.vel_cmd_m_s * dt, s.vel_cmd_m_s
    return float(np.linalg.norm(goal - q)), clear, modes, planner


@pytest.mark.parametrize(("name", "obs", "goal"), [("cup", CUP, CUP_GOAL),
                                                   ("wall", WALL, WALL_GOAL)])
def test_the_subgoal_leaves_the_cup_and_goes_round_the_wall(name: str, obs: Obstacles,
                                                            goal: np.ndarray) -> None:
    dist, clear, modes, _ = fly(obs, goal, subgoal=True)
    assert dist < 0.5 and clear > 0.0 and "subgoal" in modes, name


def test_without_the_subgoal_the_section_2_4_escape_does_not_leave_the_cup() -> None:
    dist, clear, modes, _ = fly(CUP, CUP_GOAL, subgoal=False)
    assert dist > 2.0 and clear > 0.0 and "subgoal" not in modes


def test_the_search_goes_round_a_square_by_the_hand_length() -> None:
    """A square [-1, 1]^2 grown by 0, start (-3, 0), goal (3, 0): over the corners (-1, 1),
    (1, 1) (or their mirror images), 2 sqrt(5) + 2 long."""
    origin, verts = rect(0.0, 0.0, 1.0, 1.0)
    w = build_map(None, origin[None], np.zeros((1, 2)), np.zeros(1), (verts,),
                  np.array([0]), 0.0, 0.0, 8)
    res = shortest_path(np.array([-3.0, 0.0]), np.array([3.0, 0.0]), w, 100)
    pts = np.vstack([[-3.0, 0.0], res.corners])
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    assert res.complete and length == pytest.approx(2.0 * math.sqrt(5.0) + 2.0, rel=1e-12)
    assert {tuple(np.round(np.abs(c), 9)) for c in res.corners[:-1]} == {(1.0, 1.0)}


def test_prefiltered_segment_test_equals_the_exhaustive_one() -> None:
    rng = np.random.default_rng(5)
    pos = rng.uniform(-6, 6, (12, 2))
    w = build_map(None, pos, np.zeros_like(pos), rng.uniform(0.2, 1.5, 12), None,
                  np.arange(12), 0.7, 0.5, 8)
    a, b = rng.uniform(-8, 8, (400, 2)), rng.uniform(-8, 8, (400, 2))
    np.testing.assert_array_equal(blocked(w, a, b), np.any(blocked_by(a, b, w.normals, w.soft),
                                                           axis=1))


def test_a_3d_sphere_enters_the_map_only_where_it_cuts_the_robots_height() -> None:
    pos = np.array([[5.0, 0.0, -10.0], [5.0, 3.0, -13.0]])
    w = build_map(-10.0, pos, np.zeros_like(pos), np.array([1.0, 1.0]), None,
                  np.arange(2), 0.5, 0.5, 8)
    assert w.source.tolist() == [0]          # the second is 3 m below: 1.5 m reach
    assert len(build_map(-10.0, pos[1:], np.zeros((1, 3)), np.ones(1), None, np.arange(1),
                         0.5, 0.5, 8)) == 0   # nothing at this height: an empty map
    # its cross-section at the robot's height: radius sqrt((1 + 0.5)^2 - 0) = 1.5
    assert np.max(w.soft[0] - w.normals[0] @ pos[0, :2]) == pytest.approx(1.5)


# -- termination ------------------------------------------------------------------------


def test_a_robot_that_makes_no_progress_gives_up_within_the_bound() -> None:
    """A robot that never moves (the field failing to track the carrot): a stall every
    stall_s, the map grown by clearance_m each time, and after max_stalls + 1 stalls no
    subgoal for good: within (max_stalls + 1) stall_s of the first path, plus one map
    period (stalls are counted when the map is rebuilt)."""
    cfg = SubgoalConfig(enabled=True, stall_s=2.0, max_stalls=2, rate_hz=5.0)
    sub = SubgoalPlanner(cfg, 0.5, 2)
    q = np.zeros(2)
    goal = TargetState(WALL_GOAL, np.zeros(2), np.zeros(2))
    clear = np.array([5.7])
    answers = []
    for k in range(200):
        answers.append(sub.update(0.1 * k, 0.1, q, goal, WALL, clear))
    given = [i for i, a in enumerate(answers) if a is not None]
    assert given and sub.gave_up
    assert sub.stalls == cfg.max_stalls + 1
    span = 0.1 * (given[-1] - given[0])
    assert span <= (cfg.max_stalls + 1) * cfg.stall_s + 1.0 / cfg.rate_hz + 1e-9
    assert all(a is None for a in answers[given[-1] + 1:])
    # a goal that moves on by more than the lookahead is a new task: subgoals again
    moved = TargetState(WALL_GOAL + np.array([0.0, cfg.lookahead_m + 1.0]), np.zeros(2),
                        np.zeros(2))
    assert any(sub.update(20.0 + 0.1 * k, 0.1, q, moved, WALL, clear) is not None
               for k in range(5))


def test_an_enclosed_goal_gives_no_subgoal() -> None:
    box = polygons([rect(10.0, 0.0, 0.25, 3.0), rect(14.0, 0.0, 0.25, 3.0),
                    rect(12.0, 2.75, 2.25, 0.25), rect(12.0, -2.75, 2.25, 0.25)])
    sub = SubgoalPlanner(SubgoalConfig(enabled=True), 0.5, 2)
    goal = TargetState(np.array([12.0, 0.0]), np.zeros(2), np.zeros(2))
    out = [sub.update(0.1 * k, 0.1, np.zeros(2), goal, box, np.full(4, 9.0)) for k in range(40)]
    assert all(a is None for a in out) and sub.searches >= 1


def test_fast_obstacles_are_left_to_the_field() -> None:
    moving = Obstacles(WALL.pos_m, np.array([[0.0, 2.0]]), np.zeros((1, 2)), np.zeros(1),
                       WALL.polygons)
    sub = SubgoalPlanner(SubgoalConfig(enabled=True, max_obstacle_speed_m_s=1.0), 0.5, 2)
    goal = TargetState(WALL_GOAL, np.zeros(2), np.zeros(2))
    assert all(sub.update(0.1 * k, 0.1, np.zeros(2), goal, moving, np.array([5.7])) is None
               for k in range(10))


def test_subgoal_keys_are_range_checked_and_off_by_default() -> None:
    assert PlannerConfig().subgoal.enabled is False
    for key, bad in (("rate_hz", 0.0), ("lookahead_m", 0.0), ("max_obstacles", 0),
                     ("expansions_per_s", 0.0), ("circle_sides", 3), ("clearance_m", -1.0)):
        with pytest.raises(PlannerConfigError, match=f"planner.subgoal.{key}"):
            PlannerConfig.from_mapping({"subgoal": {key: bad}})
