"""The goal gate (issue 12 item 11): a goal measurement, whatever its id, is held back when
it moves further than ``max_jump_m + max_speed_m_s * dt`` from the goal in use or carries
a velocity over ``max_speed_m_s``; the reference is forgotten only after
``reacquire_after_s`` without a goal; the intake counts what it holds back and the vehicle
keeps the goal it had."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from apf_mav.companion.config import ConfigError, config_from_dict
from apf_mav.companion.goal_gate import GoalGate, GoalSection
from apf_mav.companion.intake import TrackIntake
from apf_mav.estimation import Measurement, TrackTable
from apf_mav.estimation.config import EstimationConfig
from apf_mav.io.encode import encode_track

pytestmark = pytest.mark.unit

T0 = 1_700_000_000.0
GOAL_KEY = "apf/uav1/goal"


def goal(track_id: str, x: float, stamp: float, vel: Any = None) -> Measurement:
    return Measurement(track_id=track_id, role="goal", stamp_s=stamp,
                       pos_ned_m=np.array([x, 0.0, -2.0]),
                       vel_ned_m_s=None if vel is None else np.asarray(vel, dtype=float),
                       source_key=GOAL_KEY)


SECTION = GoalSection(max_speed_m_s=5.0, max_jump_m=2.0, reacquire_after_s=3.0)


def test_the_first_goal_is_used_then_the_bound_is_jump_plus_speed_times_dt() -> None:
    gate = GoalGate(SECTION)
    first = goal("g", 0.0, T0)
    assert gate.check(first, T0) is None
    gate.use(first, T0)
    # 0.5 s later the goal may be 2 + 5 * 0.5 = 4.5 m away, under any id
    assert gate.check(goal("other", 4.49, T0 + 0.5), T0 + 0.5) is None
    assert gate.check(goal("g", -4.49, T0 + 0.5), T0 + 0.5) is None
    reason = gate.check(goal("other", 4.51, T0 + 0.5), T0 + 0.5)
    assert reason is not None and "4.5 m from the goal in use" in reason
    assert "allowed 4.5 m" in reason and "'other'" in reason
    # the bound is on |dt|: an old stamp does not buy more than its age
    assert gate.check(goal("g", 4.49, T0 - 0.5), T0 + 0.1) is None
    assert gate.check(goal("g", 4.51, T0 - 0.5), T0 + 0.1) is not None


def test_a_velocity_over_the_maximum_is_held_back_even_for_the_first_goal() -> None:
    gate = GoalGate(SECTION)
    reason = gate.check(goal("g", 0.0, T0, vel=[3.0, 4.0, 0.1]), T0)  # |v| = 5.001
    assert reason is not None and "velocity 5.0 m/s exceeds goal.max_speed_m_s = 5" in reason
    assert gate.check(goal("g", 0.0, T0, vel=[3.0, 4.0, 0.0]), T0) is None  # exactly 5


def test_the_reference_follows_used_goals_and_is_forgotten_after_reacquire() -> None:
    gate = GoalGate(SECTION)
    x = 0.0
    for k in range(40):  # a goal moving at 4 m/s, 10 Hz: always within the bound
        m = goal("g", x, T0 + 0.1 * k)
        assert gate.check(m, T0 + 0.1 * k) is None
        gate.use(m, T0 + 0.1 * k)
        x += 0.4
    far = goal("new", 1000.0, T0 + 4.0)
    assert gate.check(far, T0 + 4.0) is not None
    # 3 s after the last goal used (at T0 + 3.9 s) anything may be taken again
    assert gate.check(far, T0 + 3.9 + 3.0) is not None
    assert gate.check(far, T0 + 3.9 + 3.01) is None


def test_a_wall_clock_step_moves_the_reference_with_it() -> None:
    gate = GoalGate(SECTION)
    gate.use(goal("g", 0.0, T0), T0)
    gate.rebase(3.0)
    # stamps on the stepped clock: 0.1 s after the reference, 0.5 m away
    assert gate.check(goal("g", 0.5, T0 + 3.1), T0 + 3.1) is None
    assert gate.check(goal("g", 2.6, T0 + 3.1), T0 + 3.1) is not None  # > 2 + 5 * 0.1


def intake(section: GoalSection = SECTION) -> TrackIntake:
    return TrackIntake(TrackTable(EstimationConfig()), GOAL_KEY, "apf/fleet/uav1/state",
                       "apf/fleet/", goal_gate=GoalGate(section))


def put(it: TrackIntake, track_id: str, x: float, stamp: float) -> None:
    it.ingest([(GOAL_KEY, encode_track(track_id, "goal", [x, 0.0, -2.0], stamp=stamp),
                stamp)])


def test_the_intake_holds_back_a_new_goal_id_1_km_away_and_keeps_the_old_goal() -> None:
    it = intake(GoalSection())  # the shipped 20 m/s, 10 m
    for k in range(10):
        put(it, "goal", 3.0, T0 + 0.05 * k)
    assert it.view(T0 + 0.45, 2).goal_pos_ned_m is not None
    put(it, "evil", 1003.0, T0 + 0.5)          # a new id, 1 km away
    put(it, "goal", 1003.0, T0 + 0.55)         # the same id, a 1 km jump
    assert it.rejected["goal"] == 2
    view = it.view(T0 + 0.6, 2)
    assert view.goal_tracks == 1 and view.goal_pos_ned_m is not None
    assert view.goal_pos_ned_m[0] == pytest.approx(3.0, abs=0.1)
    assert it.last_goal_s == T0 + 0.45  # the held-back goals do not refresh its age


def test_reacquire_must_outlast_the_goal_stale_failsafe() -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict({"vehicle": {"name": "u"}, "failsafe": {"goal_stale_s": 3.0},
                          "goal": {"reacquire_after_s": 3.0}}, env={})
    assert err.value.problems[0][0] == "goal.reacquire_after_s"
    assert "longer than failsafe.goal_stale_s + one loop period (3.05 s)" in \
        err.value.problems[0][1]
    with pytest.raises(ValidationError):
        GoalSection(max_speed_m_s=0.0)
