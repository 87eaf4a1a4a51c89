"""Planner properties (hypothesis): finite setpoints within the limits for any finite input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.params import PlannerConfig
from apf_mav.core.planner import Planner
from apf_mav.core.types import Obstacles, RobotState, TargetState

pytestmark = pytest.mark.property

coord = st.floats(-1e3, 1e3, allow_nan=False)
speed = st.floats(-50.0, 50.0, allow_nan=False)


def vec(n: int, elem: st.SearchStrategy[float]) -> st.SearchStrategy[np.ndarray]:
    return st.lists(elem, min_size=n, max_size=n).map(np.array)


@st.composite
def world(draw: st.DrawFn, n: int) -> tuple:
    m = draw(st.integers(0, 4))
    polys = tuple(draw(st.one_of(st.none(), st.floats(0.1, 5.0).map(
        lambda h: np.array([[-h, -h], [h, -h], [h, h], [-h, h]])))) for _ in range(m))
    obs = Obstacles(
        np.array([draw(vec(n, coord)) for _ in range(m)]).reshape(m, n),
        np.array([draw(vec(n, speed)) for _ in range(m)]).reshape(m, n),
        np.array([draw(vec(n, speed)) for _ in range(m)]).reshape(m, n),
        np.array([draw(st.floats(0.0, 5.0)) for _ in range(m)]),
        polygons=polys if m else None)
    if m and draw(st.booleans()):  # sometimes right at (or inside) an obstacle
        robot = RobotState(obs.pos_m[0] + draw(vec(n, st.floats(-1.0, 1.0))), draw(vec(n, speed)))
    else:
        robot = RobotState(draw(vec(n, coord)), draw(vec(n, speed)))
    goal = TargetState(draw(vec(n, coord)), draw(vec(n, speed)), draw(vec(n, speed)))
    return robot, goal, obs


@settings(max_examples=150, deadline=None)
@given(data=st.data(), n=st.sampled_from([2, 3]),
       name=st.sampled_from(["yin2009", "ge_cui2002", "khatib1986"]),
       scheme=st.sampled_from(["explicit", "implicit"]),
       vmax=st.floats(0.1, 20.0), amax=st.floats(0.1, 20.0),
       k=st.sampled_from([0.5, 1.0, 1.5, 2.0, 3.0]),
       dt=st.floats(0.01, 1.0))
def test_setpoints_are_finite_and_within_limits(data: st.DataObject, n: int, name: str,
                                                scheme: str, vmax: float, amax: float,
                                                k: float, dt: float) -> None:
    cfg = PlannerConfig.from_mapping({
        "model": name, "scheme": {"acceleration": scheme}, "yin2009": {"k": k, "j": k},
        "vehicle": {"max_speed_m_s": vmax, "max_accel_m_s2": amax},
        "safety": {"obstacle_accel_bound_m_s2": 0.3 * amax}})  # the filter on, as by default
    planner = Planner(cfg, n)
    for step_idx in range(3):  # a few ticks: the remembered acceleration feeds back
        robot, goal, obs = data.draw(world(n))
        out = planner.step(robot, goal, obs, step_idx * dt, dt)
        for arr in (out.vel_cmd_m_s, out.acc_cmd_m_s2, out.force_n, out.robot_acc_m_s2):
            assert arr.shape == (n,) and np.all(np.isfinite(arr))
        assert np.linalg.norm(out.vel_cmd_m_s) <= vmax * (1 + 1e-12)
        assert np.linalg.norm(out.acc_cmd_m_s2) <= amax * (1 + 1e-12)
        assert 0 <= out.repulsing <= len(obs) and out.mode in ("field", "waiting", "escape")
        assert out.active.shape == (len(obs),) and out.active.sum() == out.repulsing
