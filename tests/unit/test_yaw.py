"""The ``[yaw]`` policy (hand-derived headings and rate-limit steps) and the type masks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_mav.companion.interop_sections import YawSection
from apf_mav.companion.yaw import YawPolicy, turn_toward, wrap_pi
from apf_mav.io.mavlink import YawTarget
from apf_mav.io.mavlink import protocol as p

pytestmark = pytest.mark.unit

Z = np.zeros(3)


def policy(**kw: object) -> YawPolicy:
    return YawPolicy(YawSection(**kw), rover=False)  # type: ignore[arg-type]


def test_type_masks_are_protocol_md_s() -> None:
    # PROTOCOL.md's table: velocity 3527, + yaw 2503, + yaw rate 1479, + accel 3079,
    # + accel + yaw rate 1031; + accel + yaw clears the yaw bit (1024) of 3079
    assert p.velocity_mask(False, False, False) == 3527
    assert p.velocity_mask(False, True, False) == 2503
    assert p.velocity_mask(False, False, True) == 1479
    assert p.velocity_mask(True, False, False) == 3079
    assert p.velocity_mask(True, False, True) == 1031
    assert p.velocity_mask(True, True, False) == 3079 - 1024
    with pytest.raises(ValueError, match="not both"):
        p.velocity_mask(False, True, True)
    assert p.yaw_honoured("px4", "multicopter") and p.yaw_honoured("ardupilot", "multicopter")
    assert not p.yaw_honoured("px4", "rover") and not p.yaw_honoured("ardupilot", "rover")
    with pytest.raises(ValueError):
        YawTarget(yaw_rad=1.0, yaw_rate_rad_s=0.1)
    with pytest.raises(ValueError):
        YawTarget(yaw_rad=math.nan)


def test_turn_toward_takes_the_short_way() -> None:
    assert turn_toward(math.radians(170), math.radians(-170), math.radians(5)) \
        == pytest.approx(math.radians(175))
    assert turn_toward(0.0, 0.3, 1.0) == pytest.approx(0.3)
    assert wrap_pi(3 * math.pi) == pytest.approx(-math.pi)


def test_off_and_rovers_send_no_yaw() -> None:
    assert policy(mode="off").target(0.0, 0.5, Z, None, Z) is None
    rover = YawPolicy(YawSection(mode="fixed"), rover=True)
    assert rover.target(0.0, 0.5, Z, None, Z) is None
    assert policy(mode="fixed").target(0.0, None, Z, None, Z) is None  # heading unknown


def test_fixed_heading_approached_at_the_rate_limit() -> None:
    pol = policy(mode="fixed", fixed_deg=200.0, max_rate_deg_s=40.0)
    yaw = math.radians(60.0)
    seen = []
    for k in range(100):  # 20 Hz; the vehicle follows each target exactly
        tgt = pol.target(0.05 * k, yaw, Z, None, Z)
        assert tgt is not None and tgt.yaw_rad is not None
        yaw = tgt.yaw_rad
        seen.append(math.degrees(yaw))
    assert seen[0] == pytest.approx(60.0)  # the first target is where it points
    assert seen[1] == pytest.approx(62.0)  # then 40 deg/s * 0.05 s per tick
    assert seen[70] == pytest.approx(-160.0)  # 140 deg in 3.5 s; 200 deg = -160 deg
    assert seen[-1] == pytest.approx(-160.0)


def test_no_lead_over_a_vehicle_that_cannot_turn() -> None:
    pol = policy(mode="fixed", fixed_deg=90.0, max_rate_deg_s=40.0)
    for k in range(40):  # on the ground for 2 s: the heading stays at 0
        tgt = pol.target(0.05 * k, 0.0, Z, None, Z)
    assert tgt is not None and math.degrees(tgt.yaw_rad or 0.0) == pytest.approx(2.0)


def test_hold_face_goal_face_velocity() -> None:
    hold = policy(mode="hold", max_rate_deg_s=720.0)
    hold.target(0.0, 0.7, Z, np.array([0.0, 5.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    # later the vehicle drifted to 0.6 rad: hold brings it back to 0.7
    got = hold.target(0.05, 0.6, Z, np.array([0.0, 5.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert got is not None and got.yaw_rad == pytest.approx(0.7)
    goal = policy(mode="face_goal", max_rate_deg_s=720.0)
    pos, g = np.array([1.0, 1.0, 0.0]), np.array([4.0, -3.0, 0.0])  # bearing atan2(-4, 3)
    goal.target(0.0, 0.0, pos, g, Z)
    got = goal.target(1.0, 0.0, pos, g, Z)
    assert got is not None and got.yaw_rad == pytest.approx(math.atan2(-4.0, 3.0))
    near = goal.target(2.0, got.yaw_rad, g + 0.1, g, Z)  # within min_distance: keeps it
    assert near is not None and near.yaw_rad == pytest.approx(math.atan2(-4.0, 3.0))
    vel = policy(mode="face_velocity", max_rate_deg_s=720.0)
    vel.target(0.0, 0.0, Z, None, Z)
    got = vel.target(1.0, 0.0, Z, None, np.array([-1.0, -1.0, 0.5]))
    assert got is not None and got.yaw_rad == pytest.approx(-0.75 * math.pi)
    slow = vel.target(2.0, got.yaw_rad, Z, None, np.array([0.1, 0.0, 0.0]))  # < 0.3 m/s
    assert slow is not None and slow.yaw_rad == pytest.approx(-0.75 * math.pi)
    vel.release()
    assert vel.target(3.0, 0.2, Z, None, Z).yaw_rad == pytest.approx(0.2)  # type: ignore[union-attr]


def test_config_sections_refuse_bad_values_by_key() -> None:
    from apf_mav.companion.config import ConfigError, config_from_dict

    base = {"vehicle": {"name": "uav1"}}
    for extra, where in (({"yaw": {"mode": "spin"}}, "yaw.mode"),
                         ({"yaw": {"max_rate_deg_s": 0}}, "yaw.max_rate_deg_s"),
                         ({"geodetic": {"geoid_height_m": 500.0}}, "geodetic.geoid_height_m"),
                         ({"ros2": {"subscribe": [{"topic": "bad topic", "role": "goal",
                                                   "id": "g"}]}}, "ros2.subscribe.0.topic"),
                         ({"ros2": {"domain_id": 300}}, "ros2.domain_id")):
        with pytest.raises(ConfigError) as err:
            config_from_dict({**base, **extra}, env={})
        assert any(loc == where for loc, _ in err.value.problems), err.value.problems
    cfg = config_from_dict({**base, "yaw": {"mode": "face_goal"}}, env={})
    assert cfg.yaw.mode == "face_goal" and cfg.ros2.enabled is False
