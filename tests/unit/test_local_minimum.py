"""Section 2.4's monitor on hand-built sequences: trap, wait, escape, return."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.local_minimum import (
    ESCAPE,
    FIELD,
    WAITING,
    LocalMinimumMonitor,
    ObstacleView,
    segment_distance,
)
from apf_mav.core.params import LocalMinimumConfig
from apf_mav.core.types import TargetState

pytestmark = pytest.mark.unit

R_ROB = 0.5
CFG = LocalMinimumConfig(window_s=2.0, progress_m=0.5, wait_s=1.0, standoff_m=1.0,
                         goal_radius_m=1.0, escape_timeout_s=10.0)
GOAL = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))


def view(center: tuple[float, float], radius: float, q: np.ndarray) -> ObstacleView:
    c = np.array([center])
    clear = np.linalg.norm(q - c, axis=1) - radius - R_ROB
    return ObstacleView(c, np.array([[0.2, 0.0]]), np.zeros((1, 2)), np.array([radius]), clear)


def run(monitor: LocalMinimumMonitor, q: np.ndarray, center: tuple[float, float],
        t0: float, t1: float, dt: float = 0.1) -> list[str]:
    modes = []
    for n in range(round((t1 - t0) / dt)):
        modes.append(monitor.update(t0 + n * dt, q, GOAL, view(center, 1.0, q)).mode)
    return modes


def test_stuck_behind_a_blocking_obstacle_waits_then_escapes() -> None:
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    q = np.array([3.0, 0.0])              # obstacle at (5, 0) between robot and goal
    modes = run(mon, q, (5.0, 0.0), 0.0, 4.0)
    t_wait = modes.index(WAITING) * 0.1
    t_escape = modes.index(ESCAPE) * 0.1
    assert t_wait == pytest.approx(2.0, abs=0.11)       # the window
    assert t_escape - t_wait == pytest.approx(1.0, abs=0.11)  # the wait
    assert set(modes[: modes.index(WAITING)]) == {FIELD}


def test_the_escape_carrot_walks_round_the_obstacle_with_its_motion() -> None:
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    q = np.array([3.0, 0.0])
    run(mon, q, (5.0, 0.0), 0.0, 4.0)
    g = mon.update(4.0, q, GOAL, view((5.0, 0.0), 1.0, q))
    assert g.mode == ESCAPE
    carrot = g.target.pos_m
    # on the circle R_obs + R_rob + standoff about the centre, 45 deg ahead of the robot's
    # bearing (180 deg), counter-clockwise on the collinear tie: bearing 225 deg
    assert np.linalg.norm(carrot - [5.0, 0.0]) == pytest.approx(1.0 + 0.5 + 1.0)
    ang = math.degrees(math.atan2(carrot[1], carrot[0] - 5.0)) % 360
    assert ang == pytest.approx(225.0)
    np.testing.assert_array_equal(g.target.vel_m_s, [0.2, 0.0])  # moves with the obstacle


def test_escape_ends_when_the_line_of_sight_clears() -> None:
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    run(mon, np.array([3.0, 0.0]), (5.0, 0.0), 0.0, 4.0)
    assert mon.mode == ESCAPE
    side = np.array([5.0, -3.5])          # beside the obstacle: the segment to the goal is clear
    assert segment_distance(side, GOAL.pos_m, np.array([[5.0, 0.0]]))[0] > 1.0 + 0.5 + 0.5
    g = mon.update(4.1, side, GOAL, view((5.0, 0.0), 1.0, side))
    assert g.mode == FIELD and g.target is GOAL


def test_lag_with_a_clear_line_is_not_a_trap() -> None:
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    modes = run(mon, np.array([3.0, 0.0]), (5.0, 4.0), 0.0, 5.0)   # obstacle off the line
    assert set(modes) == {FIELD}


def test_progress_or_proximity_to_the_goal_is_not_a_trap() -> None:
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    modes = []
    for n in range(50):                     # approaching at 0.5 m/s: 1 m per window
        q = np.array([0.0 + 0.05 * n, 0.0])
        modes.append(mon.update(0.1 * n, q, GOAL, view((5.0, 0.0), 1.0, q)).mode)
    assert set(modes) == {FIELD}
    mon = LocalMinimumMonitor(CFG, R_ROB, 2, influence_range_m=4.0)
    near = np.array([9.5, 0.0])
    assert set(run(mon, near, (9.8, 0.0), 0.0, 5.0)) == {FIELD}


def test_disabled_monitor_always_returns_the_field_and_goal() -> None:
    mon = LocalMinimumMonitor(LocalMinimumConfig(enabled=False), R_ROB, 2, 4.0)
    q = np.array([3.0, 0.0])
    for n in range(100):
        g = mon.update(0.1 * n, q, GOAL, view((5.0, 0.0), 1.0, q))
        assert g.mode == FIELD and g.target is GOAL


def test_escape_times_out() -> None:
    cfg = LocalMinimumConfig(window_s=2.0, wait_s=1.0, escape_timeout_s=2.0)
    mon = LocalMinimumMonitor(cfg, R_ROB, 2, influence_range_m=4.0)
    q = np.array([3.0, 0.0])
    modes = []
    for n in range(80):
        modes.append(mon.update(0.1 * n, q, GOAL, view((5.0, 0.0), 1.0, q)).mode)
    i = modes.index(ESCAPE)
    assert modes[i + 20] == FIELD        # 2 s later, back to the field (fresh window)
    assert modes[i + 21] == FIELD
