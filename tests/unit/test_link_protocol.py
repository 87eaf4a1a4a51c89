"""The protocol tables against pymavlink's own (independent) decoders, and the pure
helpers against PROTOCOL.md's numbers."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from apf_mav.io.mavlink import protocol as p

pytestmark = pytest.mark.unit

PX4_BASE = 29  # CUSTOM_MODE_ENABLED | STABILIZE | GUIDED | AUTO: what PX4 sends


@pytest.mark.parametrize("name", sorted(set(p.PX4_MODES) - {"READY"}))
def test_px4_modes_decode_as_pymavlink_does(name: str) -> None:
    assert mavutil.interpret_px4_mode(PX4_BASE, p.PX4_MODES[name]) == name


def test_px4_auto_ready_is_main_4_sub_1() -> None:  # pymavlink has no name for it
    assert p.px4_decode(p.PX4_MODES["READY"]) == (4, 1)


@pytest.mark.parametrize(("mav_type", "table"), [(2, p.ARDUCOPTER_MODES),
                                                 (10, p.ARDUROVER_MODES)])
def test_ardupilot_modes_match_pymavlink(mav_type: int, table: dict[str, int]) -> None:
    theirs = mavutil.mode_mapping_bynumber(mav_type)
    for name, number in table.items():
        assert theirs[number] == name


def test_numbers_from_protocol_md() -> None:
    assert (p.PX4_MODES["OFFBOARD"], p.PX4_MODES["POSCTL"]) == (393216, 196608)
    assert (p.PX4_MODES["TAKEOFF"], p.PX4_MODES["LOITER"], p.PX4_MODES["LAND"]) == (
        33816576, 50593792, 100925440)
    assert (p.MASK_VELOCITY, p.MASK_VELOCITY_ACCEL, p.MASK_VELOCITY_YAW) == (3527, 3079, 2503)
    assert p.MASK_VELOCITY == (p.POSITION_IGNORE_BITS | p.ACCEL_IGNORE_BITS
                               | p.TypeMask.IGNORE_YAW | p.TypeMask.IGNORE_YAW_RATE)
    assert p.MASK_VELOCITY_ACCEL == (p.POSITION_IGNORE_BITS | p.TypeMask.IGNORE_YAW
                                     | p.TypeMask.IGNORE_YAW_RATE)
    assert (p.MavCmd.DO_SET_MODE, p.MavCmd.COMPONENT_ARM_DISARM, p.MavCmd.NAV_TAKEOFF) == (
        176, 400, 22)
    assert [r.value for r in p.MavResult] == [0, 1, 2, 3, 4, 5, 6]
    assert p.result_name(None) == "NO_ACK" and p.result_name(5) == "IN_PROGRESS"
    assert p.result_name(99) == "99"


def test_mode_params() -> None:
    assert p.mode_params("px4", "multicopter", "OFFBOARD") == (1.0, 6.0, 0.0)
    assert p.mode_params("px4", "rover", "LOITER") == (1.0, 4.0, 3.0)
    assert p.mode_params("ardupilot", "multicopter", "GUIDED") == (1.0, 4.0)
    assert p.mode_params("ardupilot", "rover", "HOLD") == (1.0, 4.0)
    with pytest.raises(ValueError, match="not a ardupilot multicopter mode"):
        p.mode_params("ardupilot", "multicopter", "OFFBOARD")


def test_takeoff_params() -> None:
    px4 = p.takeoff_params("px4", 3.0, 488.0)
    assert px4[:3] == (0.0, 0.0, 0.0) and px4[6] == 491.0
    assert all(math.isnan(x) for x in px4[3:6])
    assert math.isnan(p.takeoff_params("px4", 3.0, None)[6])  # PX4 uses MIS_TAKEOFF_ALT
    assert p.takeoff_params("ardupilot", 2.5, 100.0) == (0.0,) * 6 + (2.5,)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="takeoff altitude"):
            p.takeoff_params("px4", bad, 0.0)


def test_kinds_and_landed() -> None:
    assert (p.dialect_of(12), p.dialect_of(3), p.dialect_of(0)) == ("px4", "ardupilot",
                                                                    "unknown")
    assert (p.vehicle_of(2), p.vehicle_of(10), p.vehicle_of(1)) == ("multicopter", "rover",
                                                                    "other")
    assert [p.landed_of(s) for s in range(5)] == [None, True, False, False, False]
    with pytest.raises(ValueError):
        p.landed_of(5)
    assert not p.accel_allowed("ardupilot", "rover") and p.accel_allowed("px4", "rover")
    assert p.mode_name("px4", "multicopter", 393216) == "OFFBOARD"
    assert p.mode_name("unknown", "other", 7) == "UNKNOWN(7)"
