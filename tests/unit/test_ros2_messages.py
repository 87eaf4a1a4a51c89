"""The ROS 2 bridge's pieces without a network: rmw_zenoh's names, the attachment's bytes,
REP 103 frames, and messages to tracks through the same codec as JSON tracks."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
from ros2_samples import NOW, PUBLISHED, odometry, pose_stamped

from apf_mav.io.codec import decode_object
from apf_mav.io.ros2 import names
from apf_mav.io.ros2.attachment import Attachment, decode_attachment
from apf_mav.io.ros2.config import ODOMETRY, POSE_STAMPED, Ros2Settings, Ros2Subscription
from apf_mav.io.ros2.messages import (
    RosMessageError,
    enu_to_ned,
    quaternion_matrix,
    setpoint_cdr,
    status_cdr,
    track_object,
)

pytestmark = pytest.mark.unit

TS = names.typestore()


# ---------------------------------------------------------------- names
def test_type_hashes_are_the_published_ones() -> None:
    for msgtype, want in PUBLISHED.items():
        assert names.type_hash(msgtype) == want


def test_keys_and_tokens_in_rmw_zenohs_layout() -> None:
    assert names.topic_key(0, "/apf/uav1/goal_pose", POSE_STAMPED) == (
        "0/apf/uav1/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/"
        + PUBLISHED[POSE_STAMPED])
    assert names.node_token(3, "abc", 0, "/", "apf_mav") == "@ros2_lv/3/abc/0/0/NN/%/%/apf_mav"
    token = names.entity_token(3, "abc", 0, 2, "MP", "/fleet", "apf_mav", "/apf/uav1/status",
                               "std_msgs/msg/String")
    parts = token.split("/")
    # AdminSpace, domain, zid, nid, id, entity, enclave, ns, node, topic, type, hash, qos
    assert len(parts) == 13 and parts[5] == "MP" and parts[7] == "%fleet"
    assert parts[9] == "%apf%uav1%status" and parts[10] == "std_msgs::msg::dds_::String_"
    assert parts[11] == PUBLISHED["std_msgs/msg/String"]
    # qos: reliability:durability:history,depth:deadline:lifespan:liveliness (6 parts)
    assert parts[12] == "1:2:1,10:,:,:,," and len(parts[12].split(":")) == 6
    with pytest.raises(ValueError, match="not a ROS 2 name"):
        names.check_name("/bad name")
    assert names.full_name("goal", "/uav1") == "/uav1/goal"


# ---------------------------------------------------------------- attachment
def test_attachment_bytes_are_rmw_zenohs_layout() -> None:
    gid = bytes(range(16))
    raw = Attachment(7, 1_765_713_600_123_456_789, gid).encode()
    # int64 LE sequence number, int64 LE source timestamp, LEB128 length 16, the GID
    assert raw == struct.pack("<qq", 7, 1_765_713_600_123_456_789) + b"\x10" + gid
    assert len(raw) == 33
    assert decode_attachment(raw) == Attachment(7, 1_765_713_600_123_456_789, gid)
    assert "no attachment" in str(decode_attachment(None))
    assert "GID has 8 bytes" in str(decode_attachment(struct.pack("<qq", 1, 2) + b"\x08"
                                                      + bytes(8)))
    assert "not in rmw_zenoh's format" in str(decode_attachment(b"\x01\x02"))
    with pytest.raises(ValueError):
        Attachment(1, 2, b"short").encode()


# ---------------------------------------------------------------- frames and tracks
def test_enu_to_ned_and_quaternions() -> None:
    np.testing.assert_array_equal(enu_to_ned(np.array([1.0, 2.0, 3.0])), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(enu_to_ned(enu_to_ned(np.array([1.0, 2.0, 3.0]))),
                                  [1.0, 2.0, 3.0])
    # a body yawed +90 deg about ENU up (facing north): body forward (x) is ENU +y
    c = math.sqrt(0.5)
    np.testing.assert_allclose(quaternion_matrix(0.0, 0.0, c, c) @ [1.0, 0.0, 0.0],
                               [0.0, 1.0, 0.0], atol=1e-15)
    with pytest.raises(RosMessageError, match="unit quaternion"):
        quaternion_matrix(0.0, 0.0, 0.0, 0.0)


GOAL = Ros2Subscription(topic="/apf/uav1/goal_pose", role="goal", id="goal")


def test_pose_stamped_becomes_a_local_ned_track() -> None:
    obj = track_object(pose_stamped(4.0, 10.0, 2.0, NOW - 0.05), GOAL)
    assert obj["position"] == [10.0, 4.0, -2.0]  # ENU (x east, y north, z up) -> NED
    assert obj["stamp"] == pytest.approx(NOW - 0.05, abs=1e-9)
    d = decode_object(obj, NOW, source_key="k")
    assert d.measurement is not None and d.measurement.role == "goal"
    ned = track_object(pose_stamped(4.0, 10.0, 2.0),
                       GOAL.model_copy(update={"frame": "ned"}))
    assert ned["position"] == [4.0, 10.0, 2.0]


def test_the_codec_judges_ros_tracks_like_json_ones() -> None:
    far = decode_object(track_object(pose_stamped(0.0, 2e6, 0.0), GOAL), NOW)
    assert far.reason == "position[0]: 2e+06 m is outside [-1e+06, 1e+06] m"
    old = decode_object(track_object(pose_stamped(1.0, 2.0, 0.0, NOW - 60.0), GOAL), NOW)
    assert old.reason == "stamp 60.0 s in the past (max age 5.0 s)"
    nan = track_object(pose_stamped(math.nan, 2.0, 0.0), GOAL)  # NaN kept as it is ...
    d = decode_object(nan, NOW)  # ... and refused by the strict parser
    assert d.reason == "invalid JSON: non-finite number NaN (NaN and Infinity are not allowed)"
    with pytest.raises(RosMessageError, match="not a geometry_msgs/msg/PoseStamped"):
        track_object(b"\x00\x01\x00\x00\x05", GOAL)


def test_odometry_twist_in_the_child_frame_is_rotated() -> None:
    sub = Ros2Subscription(topic="/person1/odom", type=ODOMETRY, role="obstacle", id="p1",
                           radius_m=0.4)
    c = math.sqrt(0.5)
    # facing north (yaw +90 deg about up), moving forward at 2 m/s and left at 0.5 m/s:
    # in ENU that is (-0.5, 2, 0), in NED (2, -0.5, 0)
    obj = track_object(odometry((3.0, 4.0, 0.0), (0.0, 0.0, c, c), (2.0, 0.5, 0.0),
                                pos_var=0.09), sub)
    np.testing.assert_allclose(obj["velocity"], [2.0, -0.5, 0.0], atol=1e-12)
    assert obj["position"] == [4.0, 3.0, -0.0]
    assert obj["position_std"] == pytest.approx(0.3)
    assert obj["shape"] == {"type": "sphere", "radius": 0.4}
    header = sub.model_copy(update={"twist_frame": "header"})
    obj = track_object(odometry((3.0, 4.0, 0.0), (0.0, 0.0, c, c), (2.0, 0.5, 0.0)), header)
    np.testing.assert_allclose(obj["velocity"], [0.5, 2.0, 0.0])


def test_status_and_setpoint_messages_decode_with_rosbags() -> None:
    s = json.dumps({"schema": "apf-mav/status/1", "state": "ENGAGED"}).encode()
    assert TS.deserialize_cdr(status_cdr(s), "std_msgs/msg/String").data == s.decode()
    tw = TS.deserialize_cdr(setpoint_cdr(np.array([1.0, 2.0, -0.5]), NOW + 0.25, "enu",
                                         "map", yaw_rate_rad_s=0.1),
                            "geometry_msgs/msg/TwistStamped")
    assert (tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z) == (2.0, 1.0, 0.5)
    assert tw.twist.angular.z == pytest.approx(-0.1)  # about up: -(clockwise yaw rate)
    assert (tw.header.stamp.sec, tw.header.stamp.nanosec) == (int(NOW), 250_000_000)
    assert tw.header.frame_id == "map"


def test_settings_refuse_bad_names_and_duplicates() -> None:
    with pytest.raises(ValueError, match="not a ROS 2 name"):
        Ros2Settings(subscribe=(Ros2Subscription(topic="a b", role="goal", id="g"),))
    with pytest.raises(ValueError, match="listed twice"):
        Ros2Settings(namespace="/uav1", subscribe=(
            Ros2Subscription(topic="goal", role="goal", id="g"),
            Ros2Subscription(topic="/uav1/goal", role="obstacle", id="o")))
    s = Ros2Settings(enabled=True, domain_id=7, subscribe=(GOAL,))
    assert s.goal_keys() == {names.topic_key(7, "/apf/uav1/goal_pose", POSE_STAMPED)}
    assert Ros2Settings(subscribe=(GOAL,)).goal_keys() == frozenset()  # disabled
