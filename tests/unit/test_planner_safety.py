"""The safety filter inside Planner.step: on by default, last, for every force model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.core.params import PlannerConfig, PlannerConfigError
from apf_mav.core.planner import Planner
from apf_mav.core.safety import SafetyReport
from apf_mav.core.types import Obstacles, RobotState, TargetState

pytestmark = pytest.mark.unit

DT = 0.1


def cfg(model: str, **safety: object) -> PlannerConfig:
    return PlannerConfig.from_mapping({
        "model": model, "local_minimum": {"enabled": False},
        "vehicle": {"robot_radius_m": 0.5, "max_speed_m_s": 4.0, "max_accel_m_s2": 4.0},
        "safety": {"latency_s": 0.0, **safety}})


def head_on(model: str, safety_mode: str, steps: int = 120) -> tuple[float, list]:
    """A robot flying at a goal through an obstacle that comes straight at it at 2 m/s;
    the smallest surface gap and the safety reports."""
    planner = Planner(cfg(model, mode=safety_mode), 2)
    q, v = np.zeros(2), np.array([3.0, 0.0])
    goal = TargetState(np.array([30.0, 0.0]), np.zeros(2), np.zeros(2))
    pos, vel = np.array([12.0, 0.05]), np.array([-2.0, 0.0])
    gaps, reports = [], []
    for k in range(steps):
        obs = Obstacles(pos[None, :].copy(), vel[None, :].copy(), np.zeros((1, 2)),
                        np.array([1.0]))
        step = planner.step(RobotState(q, v), goal, obs, k * DT, DT)
        gaps.append(step.min_clearance_m)
        reports.append(step.safety)
        # the vehicle follows the command over the interval (a double integrator)
        q, v = q + v * DT + 0.5 * step.acc_cmd_m_s2 * DT * DT, step.vel_cmd_m_s
        pos = pos + vel * DT
    return min(gaps), reports


def test_on_by_default_and_off_by_name() -> None:
    assert PlannerConfig().safety.mode == "cbf"
    assert PlannerConfig.from_mapping({}).safety.mode == "cbf"
    off = PlannerConfig.from_mapping({"safety": {"mode": "off"}})
    assert off.safety.mode == "off"
    assert PlannerConfig.from_mapping(off.to_mapping()) == off


@pytest.mark.parametrize("model", ["yin2009", "ge_cui2002", "khatib1986"])
def test_every_model_is_filtered_and_never_collides_head_on(model: str) -> None:
    gap, reports = head_on(model, "cbf")
    assert all(isinstance(r, SafetyReport) for r in reports)
    assert gap >= 0.2 - 1e-9                             # D = the default margin_m
    assert any(r.modified for r in reports) and not any(r.infeasible for r in reports)
    gap_off, reports_off = head_on(model, "off")
    assert all(r is None for r in reports_off)
    print(f"\n{model}: smallest gap {gap:.3f} m with the filter, {gap_off:.3f} m without")


def test_the_command_is_the_filtered_acceleration_and_its_velocity() -> None:
    planner = Planner(cfg("yin2009"), 2)
    q, v = np.zeros(2), np.array([3.0, 0.0])
    goal = TargetState(np.array([30.0, 0.0]), np.zeros(2), np.zeros(2))
    obs = Obstacles(np.array([[4.0, 0.0]]), np.array([[-2.0, 0.0]]), np.zeros((1, 2)),
                    np.array([1.0]))
    step = planner.step(RobotState(q, v), goal, obs, 0.0, DT)
    assert step.safety is not None and step.safety.modified and step.safety.active_rows == (0,)
    np.testing.assert_array_equal(step.acc_cmd_m_s2, step.safety.acc_m_s2)
    np.testing.assert_allclose(step.vel_cmd_m_s, v + step.acc_cmd_m_s2 * DT)
    assert step.acc_cmd_m_s2[0] < 0.0 and np.linalg.norm(step.acc_cmd_m_s2) <= 4.0 + 1e-12
    # eq. (5) remembers what was commanded: the filtered acceleration
    s2 = Planner(cfg("yin2009", mode="off"), 2).step(RobotState(q, v), goal, obs, 0.0, DT)
    assert not np.allclose(s2.acc_cmd_m_s2, step.acc_cmd_m_s2)


def test_polygon_walls_and_the_geofence_in_the_planner() -> None:
    wall = np.array([[-0.2, -5.0], [0.2, -5.0], [0.2, 5.0], [-0.2, 5.0]])
    fence = [[-20.0, -20.0], [6.0, -20.0], [6.0, 20.0], [-20.0, 20.0]]
    planner = Planner(cfg("yin2009", geofence=fence), 2)
    q, v = np.zeros(2), np.array([3.0, 0.0])
    goal = TargetState(np.array([10.0, 0.0]), np.zeros(2), np.zeros(2))
    obs = Obstacles(np.array([[4.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1),
                    (wall,))
    gaps, edges = [], set()
    for k in range(100):
        step = planner.step(RobotState(q, v), goal, obs, k * DT, DT)
        gaps.append(step.min_clearance_m)
        edges.update(step.safety.boundaries_active)
        q, v = q + v * DT + 0.5 * step.acc_cmd_m_s2 * DT * DT, step.vel_cmd_m_s
    assert min(gaps) >= 0.2 - 1e-9 and q[0] < 4.0        # held in front of the wall
    # off the wall's centre line the goal pulls it round an end toward the fence: held in
    assert all(e.startswith("geofence") for e in edges)


def test_config_errors_name_the_key_path() -> None:
    with pytest.raises(PlannerConfigError, match=r"unknown key planner.safety.gamma"):
        PlannerConfig.from_mapping({"safety": {"gamma": 1}})
    with pytest.raises(PlannerConfigError, match=r"planner.safety must be a table"):
        PlannerConfig.from_mapping({"safety": "off"})
    with pytest.raises(PlannerConfigError,
                       match=r"planner.safety.obstacle_accel_bound_m_s2 = 1.0 must be below "
                             r".*planner.vehicle.max_accel_m_s2 = 0.9"):
        PlannerConfig.from_mapping({"vehicle": {"max_accel_m_s2": 1.0}})
    try:
        PlannerConfig.from_mapping({"safety": {"latency_s": -1}})
    except PlannerConfigError as exc:
        assert exc.problems[0][0] == "planner.safety.latency_s"
    PlannerConfig.from_mapping({"vehicle": {"max_accel_m_s2": 1.0}, "safety": {"mode": "off"}})
    assert math.isfinite(PlannerConfig().safety.margin_m)
