"""MAVLink messages the mock autopilot sends, built from a snapshot of its state.

Pure functions of (:class:`Snapshot`, encoder): no I/O. The encodings follow PROTOCOL.md:
HEARTBEAT with CUSTOM_MODE_ENABLED always and SAFETY_ARMED when armed; SYS_STATUS with the
GPS and PREARM_CHECK bits present, enabled and healthy (MAVSDK's is_global_position_ok
and is_armable); GLOBAL_POSITION_INT, HOME_POSITION and GPS_GLOBAL_ORIGIN from the mock's
geodetic frame (:mod:`sitl.geo`: WGS84, pymap3d); LOCAL_POSITION_NED relative to the
announced origin; ATTITUDE with the vehicle's heading.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import common as mavlink

from apf_mav.io.mavlink import protocol as modes
from sitl.dynamics import GRAVITY_M_S2, Vec
from sitl.geo import MockGeo
from sitl.rules import AutopilotRules, Behaviour

STREAM_IDS: dict[str, int] = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    "SYSTEM_TIME": mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "HOME_POSITION": mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "GLOBAL_POSITION_INT": mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "GPS_GLOBAL_ORIGIN": mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}
STREAM_NAMES = {v: k for k, v in STREAM_IDS.items()}
AUTOPILOT_VERSION_ID = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION

HEALTHY_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
                   | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS
                   | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
FIRMWARE_OFFICIAL = 255


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What the telemetry needs, copied under the autopilot's lock."""

    time_s: float
    autopilot_id: int
    vehicle: str
    mode: str
    custom_mode: int
    behaviour: Behaviour
    manual_input: bool
    armed: bool
    landed_state: int
    pos_ned_m: Vec
    vel_ned_m_s: Vec
    acc_ned_m_s2: Vec
    yaw_rad: float
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)     # lat, lon deg, alt m AMSL
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the announced local origin
    offset_ned_m: Vec | None = None  # home in the origin's frame (None: they coincide)
    geo_version: int = 0


def geo_fields(geo: MockGeo) -> dict[str, object]:
    """The Snapshot fields of the mock's geodetic frame (copied under the caller's lock)."""
    return {"home": geo.home, "origin": geo.origin, "offset_ned_m": geo.offset_ned_m.copy(),
            "geo_version": geo.version}


def _offset(s: Snapshot) -> Vec:
    return np.zeros(3) if s.offset_ned_m is None else s.offset_ned_m


def _global_of(s: Snapshot) -> tuple[float, float, float]:
    p = s.pos_ned_m
    lat, lon, alt = pymap3d.ned2geodetic(float(p[0]), float(p[1]), float(p[2]), *s.home)
    return float(lat), float(lon), float(alt)


def _boot_ms(s: Snapshot) -> int:
    return int(s.time_s * 1000) & 0xFFFFFFFF


def heartbeat(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    base = modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if s.behaviour.guided:
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    elif s.manual_input:
        base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if s.armed:
        base |= modes.MAV_MODE_FLAG_SAFETY_ARMED
    mav_type = (mavlink.MAV_TYPE_QUADROTOR if s.vehicle == "multicopter"
                else mavlink.MAV_TYPE_GROUND_ROVER)
    autopilot = s.autopilot_id
    status = mavlink.MAV_STATE_ACTIVE if s.armed else mavlink.MAV_STATE_STANDBY
    return enc.heartbeat_encode(mav_type, autopilot, base, s.custom_mode, status, 3)


def sys_status(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    h = HEALTHY_SENSORS
    return enc.sys_status_encode(h, h, h, 200, 16_200, 500, 90, 0, 0, 0, 0, 0, 0)


def system_time(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return enc.system_time_encode(int(time.time() * 1e6), _boot_ms(s))


def extended_sys_state(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return enc.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def home_position(s: Snapshot, enc: mavlink.MAVLink,
                  local_xyz: bool = True) -> mavlink.MAVLink_message:
    """HOME_POSITION: home's lat/lon/alt; x, y, z its local position (PX4), or zeros
    (``local_xyz`` False: ArduPilot sends 0, 0, 0)."""
    lat, lon, alt = s.home
    x, y, z = (float(v) for v in _offset(s)) if local_xyz else (0.0, 0.0, 0.0)
    return enc.home_position_encode(round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                                    x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                    int(s.time_s * 1e6))


def gps_global_origin(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    """GPS_GLOBAL_ORIGIN: the local frame's origin (degE7, mm AMSL)."""
    lat, lon, alt = s.origin
    return enc.gps_global_origin_encode(round(lat * 1e7), round(lon * 1e7),
                                        round(alt * 1000), int(s.time_s * 1e6))


def local_position_ned(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    p, v = s.pos_ned_m + _offset(s), s.vel_ned_m_s
    return enc.local_position_ned_encode(_boot_ms(s), float(p[0]), float(p[1]), float(p[2]),
                                         float(v[0]), float(v[1]), float(v[2]))


def attitude(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    """Roll and pitch a multicopter needs for its horizontal acceleration (small tilt)."""
    roll = pitch = 0.0
    if s.vehicle == "multicopter":
        c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        a = s.acc_ned_m_s2
        a_fwd, a_right = c * a[0] + sn * a[1], -sn * a[0] + c * a[1]
        pitch = -math.atan2(a_fwd, GRAVITY_M_S2)
        roll = math.atan2(a_right, GRAVITY_M_S2)
    return enc.attitude_encode(_boot_ms(s), roll, pitch, s.yaw_rad, 0.0, 0.0, 0.0)


def global_position_int(s: Snapshot, enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    lat, lon, alt = _global_of(s)
    v = np.round(s.vel_ned_m_s * 100.0).astype(int)
    hdg = round(math.degrees(s.yaw_rad) % 360.0 * 100) % 36000
    return enc.global_position_int_encode(_boot_ms(s), round(lat * 1e7),
                                          round(lon * 1e7), round(alt * 1000),
                                          round(-float(s.pos_ned_m[2]) * 1000),
                                          int(v[0]), int(v[1]), int(v[2]), hdg)


def autopilot_version(rules: AutopilotRules, system_id: int, seed: int,
                      enc: mavlink.MAVLink) -> mavlink.MAVLink_message:
    caps = CAPABILITIES | rules.param_encoding_capability
    major, minor = rules.firmware_version
    sw = (major << 24) | (minor << 16) | FIRMWARE_OFFICIAL
    uid = (0x4D4F434B << 24) | ((seed & 0xFFFF) << 8) | system_id  # "MOCK", seed, sysid
    return enc.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                        0, 0, uid & 0xFFFFFFFFFFFFFFFF)
