"""ROS 2 messages <-> apf-mav: CDR by rosbags, frames by REP 103, tracks as v1 objects.

CDR (with its 4-byte encapsulation header, little-endian) is encoded and decoded by
``rosbags`` (``typestore.serialize_cdr`` / ``deserialize_cdr``), never by hand.

Frames. REP 103: ROS world frames are ENU (x east, y north, z up), bodies FLU. apf-mav's
local frame is the autopilot's NED. A topic's ``frame`` says which axes its header frame
has; ENU -> NED is ``(n, e, d) = (y, x, -z)``, its own inverse. An Odometry twist in the
body (``child_frame_id``, REP 103) is first rotated into the header frame by the pose's
orientation quaternion ``q`` (``v_header = R(q) v_body``; FLU in ENU, or FRD in NED),
which must then be a unit quaternion (within 1e-3).

A received message becomes a **track object** (the v1 JSON object, local NED) that the
companion judges with the very same codec as a JSON track (:func:`apf_mav.io.codec
.decode_object`): bounds, stamps, shapes. The header stamp is the measurement time (UNIX
seconds: ROS time; a zero stamp means "now"); non-finite numbers are kept as they are, so
the codec refuses them with its usual reason.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from apf_mav.io.encode import SCHEMA_V1
from apf_mav.io.ros2.config import ODOMETRY, STRING, TWIST_STAMPED, Frame, Ros2Subscription
from apf_mav.io.ros2.names import typestore


def _type(name: str) -> Any:
    """A message class of the (lazily built) Jazzy type store."""
    return typestore().types[name]


class RosMessageError(ValueError):
    """A message that cannot become a track (the text says why)."""


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """(x east, y north, z up) -> (north, east, down); also NED -> ENU (an involution)."""
    return np.array([v[1], v[0], -v[2]], dtype=float)


def to_ned(frame: Frame, v: np.ndarray) -> np.ndarray:
    """A vector of a ``frame`` ('enu' or 'ned') topic in local NED."""
    return enu_to_ned(v) if frame == "enu" else np.asarray(v, dtype=float)


def from_ned(frame: Frame, v: np.ndarray) -> np.ndarray:
    """A local NED vector in a ``frame`` topic's axes."""
    return to_ned(frame, v)


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """R(q) of a unit quaternion (Hamilton, as ROS): ``v_parent = R @ v_child``."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and abs(norm - 1.0) <= 1e-3):
        raise RosMessageError(f"pose.orientation is not a unit quaternion (|q| = {norm:g}); "
                              "it is needed to rotate the child-frame twist")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def stamp_s(header: Any) -> float | None:
    """The header stamp in UNIX seconds, None when zero (unset)."""
    sec, nsec = int(header.stamp.sec), int(header.stamp.nanosec)
    return None if sec == 0 and nsec == 0 else sec + nsec * 1e-9


def ros_time(t_s: float) -> Any:
    """builtin_interfaces/Time of UNIX seconds."""
    sec = math.floor(t_s)
    return _type("builtin_interfaces/msg/Time")(
        sec=int(sec), nanosec=min(round((t_s - sec) * 1e9), 999_999_999))


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _std(cov: np.ndarray, idx: tuple[int, int, int]) -> float | None:
    """sqrt of the largest of three covariance diagonal entries, None if not positive."""
    top = max(float(cov[i]) for i in idx)
    return math.sqrt(top) if math.isfinite(top) and top > 0.0 else None


def track_object(cdr: bytes, sub: Ros2Subscription) -> dict[str, Any]:
    """The v1 track object (local NED) of one CDR message of ``sub``'s topic.

    Raises
    ------
    RosMessageError
        The bytes are not a ``sub.type`` message, or its orientation is unusable.
    """
    try:
        msg: Any = typestore().deserialize_cdr(cdr, sub.type)
    except Exception as exc:  # rosbags raises several types for truncated/garbled CDR
        raise RosMessageError(f"not a {sub.type} CDR message ({type(exc).__name__})") from None
    obj: dict[str, Any] = {"schema": SCHEMA_V1, "id": sub.id, "role": sub.role,
                           "frame": "local_ned"}
    stamp = stamp_s(msg.header)
    if stamp is not None:
        obj["stamp"] = stamp
    pose = msg.pose.pose if sub.type == ODOMETRY else msg.pose
    obj["position"] = to_ned(sub.frame, _vec(pose.position)).tolist()
    pos_std, vel_std = sub.position_std_m, sub.velocity_std_m_s
    if sub.type == ODOMETRY:
        lin = _vec(msg.twist.twist.linear)
        if sub.twist_frame == "child":
            o = pose.orientation
            lin = quaternion_matrix(o.x, o.y, o.z, o.w) @ lin
        obj["velocity"] = to_ned(sub.frame, lin).tolist()
        pos_std = pos_std or _std(np.asarray(msg.pose.covariance), (0, 7, 14))
        vel_std = vel_std or _std(np.asarray(msg.twist.covariance), (0, 7, 14))
    if pos_std is not None:
        obj["position_std"] = pos_std
    if vel_std is not None:
        obj["velocity_std"] = vel_std
    if sub.radius_m > 0.0:
        obj["shape"] = {"type": "sphere", "radius": sub.radius_m}
    return obj


def status_cdr(status_json: bytes) -> bytes:
    """std_msgs/msg/String holding the status JSON, as CDR."""
    return bytes(typestore().serialize_cdr(_type(STRING)(data=status_json.decode("utf-8")),
                                         STRING))


def setpoint_cdr(vel_ned_m_s: np.ndarray, t_s: float, frame: Frame, frame_id: str,
                 yaw_rate_rad_s: float = 0.0) -> bytes:
    """geometry_msgs/msg/TwistStamped of a velocity setpoint: linear velocity in
    ``frame`` axes, angular z the yaw rate (about up in ENU, down in NED)."""
    v = from_ned(frame, np.asarray(vel_ned_m_s, dtype=float))
    wz = -yaw_rate_rad_s if frame == "enu" else yaw_rate_rad_s
    vector3 = _type("geometry_msgs/msg/Vector3")
    msg = _type(TWIST_STAMPED)(
        header=_type("std_msgs/msg/Header")(stamp=ros_time(t_s), frame_id=frame_id),
        twist=_type("geometry_msgs/msg/Twist")(
            linear=vector3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
            angular=vector3(x=0.0, y=0.0, z=float(wz))))
    return bytes(typestore().serialize_cdr(msg, TWIST_STAMPED))
