"""Flight-mode encodings of PX4 and ArduPilot, and SET_POSITION_TARGET type masks.

Facts from ``shared/PROTOCOL.md`` (px4_custom_mode.h, ArduPilot's mode enums, common.xml).
Both the companion's MAVLink link and the mock autopilot use these tables; the test suite
checks them against pymavlink's own decoders (``mavutil.interpret_px4_mode`` and
``mavutil.mode_mapping_bynumber``), which are independent of this module.
"""

from __future__ import annotations

from enum import IntEnum

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Px4Main(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class Px4AutoSub(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """custom_mode = main << 16 | sub << 24 (OFFBOARD = 393216, AUTO_LOITER = 50593792)."""
    return (int(main) << 16) | (int(sub) << 24)


def px4_decode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) from a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# Mode names as pymavlink's mavutil spells them.
PX4_MODES: dict[str, int] = {
    "MANUAL": px4_custom_mode(Px4Main.MANUAL),
    "ALTCTL": px4_custom_mode(Px4Main.ALTCTL),
    "POSCTL": px4_custom_mode(Px4Main.POSCTL),
    "ACRO": px4_custom_mode(Px4Main.ACRO),
    "OFFBOARD": px4_custom_mode(Px4Main.OFFBOARD),
    "STABILIZED": px4_custom_mode(Px4Main.STABILIZED),
    "READY": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.READY),
    "TAKEOFF": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.TAKEOFF),
    "LOITER": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.LOITER),
    "MISSION": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.MISSION),
    "RTL": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.RTL),
    "LAND": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.LAND),
    "FOLLOWME": px4_custom_mode(Px4Main.AUTO, Px4AutoSub.FOLLOW_TARGET),
}

# ArduPilot custom_mode numbers (subset the project uses or may meet).
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
    "RTL": 6, "CIRCLE": 7, "LAND": 9, "POSHOLD": 16, "BRAKE": 17, "FOLLOW": 23,
}
ARDUROVER_MODES: dict[str, int] = {
    "MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "FOLLOW": 6,
    "SIMPLE": 7, "AUTO": 10, "RTL": 11, "SMART_RTL": 12, "GUIDED": 15,
}


def mode_table(dialect: str, vehicle: str) -> dict[str, int]:
    """Name -> custom_mode for ``dialect`` in {px4, ardupilot}, ``vehicle`` in
    {multicopter, rover}."""
    if dialect == "px4":
        return PX4_MODES
    if dialect == "ardupilot":
        return ARDUCOPTER_MODES if vehicle == "multicopter" else ARDUROVER_MODES
    raise ValueError(f"unknown dialect {dialect!r}: expected 'px4' or 'ardupilot'")


def mode_name(dialect: str, vehicle: str, custom_mode: int) -> str:
    """The mode's name, or ``UNKNOWN(<n>)``."""
    for name, value in mode_table(dialect, vehicle).items():
        if value == custom_mode:
            return name
    return f"UNKNOWN({custom_mode})"


# The mode the companion flies in, and the mode it hands over to when it lets go.
OFFBOARD_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}
HOLD_MODE = {("px4", "multicopter"): "LOITER", ("px4", "rover"): "LOITER",
             ("ardupilot", "multicopter"): "BRAKE", ("ardupilot", "rover"): "HOLD"}
LAND_MODE = {"px4": "LAND", "ardupilot": "LAND"}


class TypeMask(IntEnum):
    """SET_POSITION_TARGET_LOCAL_NED.type_mask values (ignore bits set = field ignored)."""

    IGNORE_PX = 1
    IGNORE_PY = 2
    IGNORE_PZ = 4
    IGNORE_VX = 8
    IGNORE_VY = 16
    IGNORE_VZ = 32
    IGNORE_AX = 64
    IGNORE_AY = 128
    IGNORE_AZ = 256
    FORCE = 512
    IGNORE_YAW = 1024
    IGNORE_YAW_RATE = 2048


MASK_VELOCITY = 3527  # 0x0DC7: velocity only
MASK_VELOCITY_YAW = 2503  # velocity + yaw (what MAVSDK's set_velocity_ned sends)
MASK_VELOCITY_YAW_RATE = 1479
MASK_VELOCITY_ACCEL = 3079  # velocity + acceleration feed-forward
MASK_VELOCITY_ACCEL_YAW_RATE = 1031
MASK_POSITION = 3576  # position only (velocity, acceleration, yaw, yaw rate ignored)
ACCEL_IGNORE_BITS = TypeMask.IGNORE_AX | TypeMask.IGNORE_AY | TypeMask.IGNORE_AZ
VELOCITY_IGNORE_BITS = TypeMask.IGNORE_VX | TypeMask.IGNORE_VY | TypeMask.IGNORE_VZ
POSITION_IGNORE_BITS = TypeMask.IGNORE_PX | TypeMask.IGNORE_PY | TypeMask.IGNORE_PZ

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7  # ArduPilot only: position relative to the vehicle
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9  # ArduPilot only: like BODY_NED
