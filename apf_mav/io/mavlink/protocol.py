"""MAVLink facts the companion's link and the mock autopilot (``sitl/``) share.

Numbers from ``shared/PROTOCOL.md`` (common.xml, px4_custom_mode.h, ArduPilot's mode
enums). Pure data and pure functions: no I/O, no pymavlink import, so ``sitl/`` and the
tests can use it freely. The test suite checks the mode tables against pymavlink's own
decoders (``mavutil.interpret_px4_mode``, ``mavutil.mode_mapping_bynumber``).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Literal

Dialect = Literal["px4", "ardupilot", "unknown"]
VehicleKind = Literal["multicopter", "rover", "other"]


class MavCmd(IntEnum):
    """MAV_CMD numbers used by the link or the mock autopilot."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520


MAV_CMD_NAV_RETURN_TO_LAUNCH = MavCmd.NAV_RETURN_TO_LAUNCH
MAV_CMD_NAV_LAND = MavCmd.NAV_LAND
MAV_CMD_NAV_TAKEOFF = MavCmd.NAV_TAKEOFF
MAV_CMD_DO_SET_MODE = MavCmd.DO_SET_MODE
MAV_CMD_COMPONENT_ARM_DISARM = MavCmd.COMPONENT_ARM_DISARM
ARM_FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM param2: force (arm or disarm)


class MavResult(IntEnum):
    """MAV_RESULT of a COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5  # a final ACK must follow
    CANCELLED = 6


MAV_RESULT_ACCEPTED = MavResult.ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = MavResult.TEMPORARILY_REJECTED
MAV_RESULT_DENIED = MavResult.DENIED
MAV_RESULT_UNSUPPORTED = MavResult.UNSUPPORTED
MAV_RESULT_FAILED = MavResult.FAILED
MAV_RESULT_IN_PROGRESS = MavResult.IN_PROGRESS
MAV_RESULT_CANCELLED = MavResult.CANCELLED


def result_name(result: int | None) -> str:
    """``ACCEPTED`` ... for a MAV_RESULT, ``NO_ACK`` for None, the number if unknown."""
    if result is None:
        return "NO_ACK"
    try:
        return MavResult(result).name
    except ValueError:
        return str(result)


class LandedState(IntEnum):
    """MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


def landed_of(state: int) -> bool | None:
    """True on the ground, False in the air (taking off and landing count as air), None
    when undefined. ValueError for a number MAV_LANDED_STATE does not have."""
    s = LandedState(state)
    if s == LandedState.UNDEFINED:
        return None
    return s == LandedState.ON_GROUND


MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8  # "not a flight stack": what a companion announces
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_STATE_CRITICAL = 5
MAV_STATE_ACTIVE = 4

# MAV_TYPE groups: quad, coaxial, heli, hexa, octo, tri, dodeca, decarotor -> multicopter;
# ground rover, surface boat -> rover.
MULTICOPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15, 29, 35})
ROVER_TYPES = frozenset({10, 11})


def dialect_of(autopilot: int) -> Dialect:
    """The dialect a HEARTBEAT.autopilot announces."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return "px4"
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return "unknown"


def vehicle_of(mav_type: int) -> VehicleKind:
    """The vehicle kind a HEARTBEAT.type announces."""
    if mav_type in MULTICOPTER_TYPES:
        return "multicopter"
    if mav_type in ROVER_TYPES:
        return "rover"
    return "other"


def table_kind(vehicle: str) -> Literal["multicopter", "rover"]:
    """Mode tables know multicopter and rover; anything else uses the multicopter one."""
    return "rover" if vehicle == "rover" else "multicopter"


# --------------------------------------------------------------------------------------
# Modes
# --------------------------------------------------------------------------------------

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
    """The mode's name, or ``UNKNOWN(<n>)`` (also for an unknown dialect)."""
    if dialect not in ("px4", "ardupilot"):
        return f"UNKNOWN({custom_mode})"
    for name, value in mode_table(dialect, table_kind(vehicle)).items():
        if value == custom_mode:
            return name
    return f"UNKNOWN({custom_mode})"


# The mode the companion flies in, and the mode it hands over to when it lets go.
OFFBOARD_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}
HOLD_MODE = {("px4", "multicopter"): "LOITER", ("px4", "rover"): "LOITER",
             ("ardupilot", "multicopter"): "BRAKE", ("ardupilot", "rover"): "HOLD"}
LAND_MODE = {"px4": "LAND", "ardupilot": "LAND"}


def mode_params(dialect: str, vehicle: str, name: str) -> tuple[float, ...]:
    """DO_SET_MODE params for ``name``: PX4 (1, main, sub), ArduPilot (1, mode number).
    ValueError for a name the dialect's table has not."""
    table = mode_table(dialect, table_kind(vehicle))
    if name not in table:
        raise ValueError(f"mode {name!r} is not a {dialect} {vehicle} mode; "
                         f"known: {', '.join(sorted(table))}")
    custom = table[name]
    flag = float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if dialect == "px4":
        main, sub = px4_decode(custom)
        return (flag, float(main), float(sub))
    return (flag, float(custom))


def takeoff_params(dialect: str | None, alt_m: float,
                   home_alt_amsl_m: float | None) -> tuple[float, ...]:
    """MAV_CMD_NAV_TAKEOFF params for ``alt_m`` metres above home.

    ArduPilot reads param7 as the altitude above home. PX4 reads param7 as AMSL: home
    altitude + ``alt_m``, or NaN (PX4 then uses MIS_TAKEOFF_ALT) while no HOME_POSITION
    was heard; its lat/lon/yaw (params 4-6) are NaN ("here"). ValueError unless
    ``alt_m`` is finite and > 0.
    """
    if not (math.isfinite(alt_m) and alt_m > 0.0):
        raise ValueError(f"takeoff altitude must be finite and > 0 m, got {alt_m}")
    if dialect == "px4":
        nan = float("nan")
        param7 = nan if home_alt_amsl_m is None else home_alt_amsl_m + float(alt_m)
        return (0.0, 0.0, 0.0, nan, nan, nan, param7)
    return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(alt_m))


MSG_ID_GPS_GLOBAL_ORIGIN = 49
MSG_ID_HOME_POSITION = 242

# --------------------------------------------------------------------------------------
# SET_POSITION_TARGET_LOCAL_NED
# --------------------------------------------------------------------------------------

class TypeMask(IntEnum):
    """SET_POSITION_TARGET_LOCAL_NED.type_mask bits (set = field ignored)."""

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
MASK_VELOCITY_ACCEL_YAW = 2055  # velocity + acceleration + yaw
MASK_VELOCITY_ACCEL_YAW_RATE = 1031
MASK_POSITION = 3576  # position only (velocity, acceleration, yaw, yaw rate ignored)
ACCEL_IGNORE_BITS = TypeMask.IGNORE_AX | TypeMask.IGNORE_AY | TypeMask.IGNORE_AZ
VELOCITY_IGNORE_BITS = TypeMask.IGNORE_VX | TypeMask.IGNORE_VY | TypeMask.IGNORE_VZ
POSITION_IGNORE_BITS = TypeMask.IGNORE_PX | TypeMask.IGNORE_PY | TypeMask.IGNORE_PZ

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7  # ArduPilot only: position relative to the vehicle
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9  # ArduPilot only: like BODY_NED


def velocity_mask(accel: bool, yaw: bool, yaw_rate: bool) -> int:
    """The type_mask of a velocity setpoint with acceleration feed-forward, a yaw angle or
    a yaw rate (at most one of yaw and yaw rate)."""
    if yaw and yaw_rate:
        raise ValueError("a setpoint takes a yaw angle or a yaw rate, not both")
    if accel:
        return MASK_VELOCITY_ACCEL_YAW if yaw else (
            MASK_VELOCITY_ACCEL_YAW_RATE if yaw_rate else MASK_VELOCITY_ACCEL)
    return MASK_VELOCITY_YAW if yaw else (MASK_VELOCITY_YAW_RATE if yaw_rate
                                          else MASK_VELOCITY)


def yaw_honoured(dialect: str, vehicle: str) -> bool:
    """Whether the autopilot turns to a setpoint's yaw (PROTOCOL.md): multicopters do; a
    PX4 rover ignores it (only vx, vy are used) and an ArduPilot rover steers to
    atan2(vy, vx), so neither is sent yaw."""
    return vehicle != "rover"


def accel_allowed(dialect: str, vehicle: str) -> bool:
    """Acceleration feed-forward is sent except to ArduPilot rovers (PROTOCOL.md: Rover
    rejects setpoints whose acceleration bits are not all "ignore")."""
    return not (dialect == "ardupilot" and vehicle == "rover")
