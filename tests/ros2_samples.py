"""ROS 2 messages as a ROS 2 node would send them (rosbags' CDR), for the bridge's tests."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from apf_mav.io.ros2 import names
from apf_mav.io.ros2.attachment import Attachment
from apf_mav.io.ros2.config import ODOMETRY, POSE_STAMPED

TS = names.typestore()
# as `ros2 topic info -v` prints them on Jazzy (REP 2011 type description hashes)
PUBLISHED = {
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "nav_msgs/msg/Odometry":
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/TwistStamped":
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "std_msgs/msg/String":
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
}
NOW = 1_765_713_600.0


def pose_stamped(x: float, y: float, z: float, t: float = NOW, frame_id: str = "map") -> bytes:
    T = TS.types
    msg = T[POSE_STAMPED](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=int(t), nanosec=round((t - int(t)) * 1e9)), frame_id=frame_id),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    return bytes(TS.serialize_cdr(msg, POSE_STAMPED))


def odometry(pos: tuple[float, float, float], quat: tuple[float, float, float, float],
             lin: tuple[float, float, float], pos_var: float = 0.0, t: float = NOW) -> bytes:
    T = TS.types
    cov = np.zeros(36)
    cov[[0, 7, 14]] = pos_var
    msg = T[ODOMETRY](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=int(t), nanosec=0), frame_id="odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=pos[0], y=pos[1], z=pos[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2],
                                                          w=quat[3])), covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
            linear=T["geometry_msgs/msg/Vector3"](x=lin[0], y=lin[1], z=lin[2]),
            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)))
    return bytes(TS.serialize_cdr(msg, ODOMETRY))


class RosNodePublisher:
    """What an rmw_zenoh publisher puts on the wire: CDR with an attachment."""

    def __init__(self, session: Any, key: str) -> None:
        self.gid = bytes(range(100, 116))
        self.seq = 0
        self._matched = threading.Event()
        self.pub = session.declare_publisher(key)
        self._listener = self.pub.declare_matching_listener(
            lambda st: self._matched.set() if st.matching else None)
        if self.pub.matching_status.matching:
            self._matched.set()

    def wait_matched(self, timeout_s: float) -> bool:
        return self._matched.wait(timeout_s)

    def put(self, cdr: bytes, attach: bool = True) -> None:
        self.seq += 1
        att = Attachment(self.seq, time.time_ns(), self.gid).encode() if attach else None
        self.pub.put(cdr, attachment=att)

    def close(self) -> None:
        self._listener.undeclare()
        self.pub.undeclare()
