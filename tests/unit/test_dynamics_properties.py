"""Properties of the mock-autopilot dynamics for any command (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl import dynamics as dyn
from sitl.dynamics import MotionCommand, VehicleState
from sitl.params import VehicleLimits
from sitl.vehicle_loops import FirstOrderLoop

pytestmark = pytest.mark.property

LIM = VehicleLimits(max_speed_xy_m_s=5.0, max_speed_up_m_s=3.0, max_speed_down_m_s=1.5,
                    max_accel_xy_m_s2=3.0, max_accel_up_m_s2=4.0, max_accel_down_m_s2=2.0,
                    takeoff_speed_m_s=1.5, land_speed_m_s=0.7,
                    max_turn_rate_rad_s=math.radians(90.0), rtl_alt_m=10.0)
comp = st.floats(-20.0, 20.0, allow_nan=False)
vec = st.tuples(comp, comp, comp)


@settings(max_examples=60, deadline=None)
@given(v0=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-1.4, 1.4)),
       cmds=st.lists(vec, min_size=1, max_size=8), z0=st.floats(-20.0, 0.0))
def test_multicopter_respects_limits_and_the_ground(v0: tuple[float, float, float],
                                                    cmds: list[tuple[float, float, float]],
                                                    z0: float) -> None:
    state = VehicleState(np.array([0.0, 0.0, z0]), np.array(v0), np.zeros(3))
    for c in cmds:
        for _ in range(25):
            prev = state
            state = dyn.step_multicopter(state, MotionCommand(np.array(c), np.zeros(3)), 0.02,
                                         FirstOrderLoop(0.3), LIM, True)
            a = state.acc_ned_m_s2
            if state.pos_ned_m[2] < 0.0:  # ground contact may stop it harder
                assert np.hypot(a[0], a[1]) <= LIM.max_accel_xy_m_s2 + 1e-9
                assert -LIM.max_accel_up_m_s2 - 1e-9 <= a[2] <= LIM.max_accel_down_m_s2 + 1e-9
            assert state.pos_ned_m[2] <= 0.0  # never below ground
            # speed never grows past the limit (it may start above it and come down)
            sp, sp0 = np.hypot(*state.vel_ned_m_s[:2]), np.hypot(*prev.vel_ned_m_s[:2])
            assert sp <= max(LIM.max_speed_xy_m_s, sp0) + 1e-9


@settings(max_examples=60, deadline=None)
@given(cmds=st.lists(vec, min_size=1, max_size=6))
def test_rover_heading_speed_turn_rate_and_no_reversing(
        cmds: list[tuple[float, float, float]]) -> None:
    lim = VehicleLimits(**{**{f: getattr(LIM, f) for f in VehicleLimits.__dataclass_fields__},
                           "max_accel_xy_m_s2": 1.0, "max_speed_xy_m_s": 2.0})
    state = VehicleState.at_rest()
    for c in cmds:
        for _ in range(25):
            prev = state
            state = dyn.step_rover_heading_speed(state, MotionCommand(np.array(c), np.zeros(3)),
                                                 0.02, 0.3, lim, True)
            turn = abs(dyn.wrap_pi(state.yaw_rad - prev.yaw_rad))
            assert turn <= lim.max_turn_rate_rad_s * 0.02 + 1e-9
            fwd = np.array([math.cos(state.yaw_rad), math.sin(state.yaw_rad), 0.0])
            assert state.vel_ned_m_s @ fwd >= -1e-12  # no reversing
            assert np.linalg.norm(state.vel_ned_m_s) <= lim.max_speed_xy_m_s + 1e-9
            assert state.pos_ned_m[2] == 0.0
