"""The ROS 2 bridge over real Zenoh (two peers on 127.0.0.1, scouting off): a test "ROS 2
node" speaks rmw_zenoh's wire format as its source has it (keys with the published type
hashes, CDR by rosbags, the 33-byte attachment); the bridge reads its PoseStamped as
tracks, refuses what rmw_zenoh would not have sent, and publishes status and setpoints
that are byte for byte rosbags' encoding, with attachments and liveliness tokens."""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import free_port
from ros2_samples import PUBLISHED, RosNodePublisher, pose_stamped
from waiting import Feed, wait_until

from apf_mav.io.codec import decode
from apf_mav.io.ros2 import Ros2Settings, Ros2Subscription, RosBridge
from apf_mav.io.ros2.attachment import Attachment, decode_attachment
from apf_mav.io.ros2.names import typestore
from apf_mav.io.zenoh_io import loopback_settings, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

DOMAIN = 0
GOAL_KEY = f"{DOMAIN}/apf/uav1/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/" \
    + PUBLISHED["geometry_msgs/msg/PoseStamped"]
STATUS_KEY = f"{DOMAIN}/apf/uav1/status/std_msgs::msg::dds_::String_/" \
    + PUBLISHED["std_msgs/msg/String"]
SETPOINT_KEY = f"{DOMAIN}/apf/uav1/setpoint/geometry_msgs::msg::dds_::TwistStamped_/" \
    + PUBLISHED["geometry_msgs/msg/TwistStamped"]
SETTINGS = Ros2Settings(
    enabled=True, domain_id=DOMAIN,
    subscribe=(Ros2Subscription(topic="/apf/uav1/goal_pose", role="goal", id="goal"),),
    status_topic="/apf/uav1/status", setpoint_topic="/apf/uav1/setpoint")


@pytest.fixture
def sessions() -> Iterator[tuple[Any, Any]]:
    port = free_port()
    with open_session(loopback_settings(listen=str(port))) as ours, \
            open_session(loopback_settings(connect=f"tcp/127.0.0.1:{port}")) as ros:
        yield ours, ros


def test_pose_stamped_in_as_tracks_and_foreign_samples_refused(sessions) -> None:  # type: ignore[no-untyped-def]
    ours, ros = sessions
    with RosBridge(ours, SETTINGS) as bridge:
        node = RosNodePublisher(ros, GOAL_KEY)
        other = ros.declare_publisher(GOAL_KEY.rsplit("/", 1)[0] + "/RIHS01_" + "0" * 64)
        try:
            assert node.wait_matched(20.0), "the bridge never subscribed"
            now = time.time()
            for k in range(3):
                node.put(pose_stamped(4.0 + k, 10.0, 2.0, now - 0.01 * (3 - k)))
            node.put(pose_stamped(0.0, 0.0, 0.0, now), attach=False)  # rmw_zenoh drops it
            other.put(pose_stamped(1.0, 1.0, 1.0, now), attachment=struct.pack("<qq", 1, 1)
                      + b"\x10" + bytes(16))  # another type hash
            got: list[tuple[str, bytes, float]] = []
            wait_until(lambda: bool(got.extend(bridge.input.drain(time.time())))
                       or (len(got) >= 3 and sum(bridge.input.rejected.values()) >= 2), 20.0,
                       "three tracks and two refusals")
        finally:
            other.undeclare()
            node.close()
    assert bridge.input.rejected == {"attachment": 1, "type_hash": 1, "cdr": 0}
    assert [k for k, _, _ in got] == [GOAL_KEY] * 3  # the source key: our type hash
    for k, (key, payload, recv) in enumerate(got):
        (d,) = decode(payload, recv, source_key=key)
        m = d.measurement
        assert m is not None, d.reason
        np.testing.assert_array_equal(m.pos_ned_m, [10.0, 4.0 + k, -2.0])  # ENU -> NED
        assert m.role == "goal" and m.track_id == "goal"


def test_status_and_setpoints_out_as_ros_messages(sessions) -> None:  # type: ignore[no-untyped-def]
    ours, ros = sessions
    status: Feed[Any] = Feed()
    setpoints: Feed[Any] = Feed()
    subs = [ros.declare_subscriber(STATUS_KEY, status.put),
            ros.declare_subscriber(SETPOINT_KEY, setpoints.put)]
    try:
        with RosBridge(ours, SETTINGS) as bridge:
            body = json.dumps({"schema": "apf-mav/status/1", "state": "READY"}).encode()
            out = bridge.output
            assert out.status is not None and out.setpoint is not None
            wait_until(lambda: out.status._pub.matching_status.matching  # type: ignore[union-attr]
                       and out.setpoint._pub.matching_status.matching,  # type: ignore[union-attr]
                       20.0, "the ROS node's subscriptions")
            t0 = time.time()
            out.put(body)
            out.put(body)
            out.publish_setpoint(np.array([1.0, 2.0, -0.5]), 1_765_713_600.5)
            s2 = status.wait_for(lambda s: True, 10.0, "status")
            status.wait_for(lambda s: len(status) >= 2, 10.0, "two statuses")
            sp = setpoints.wait_for(lambda s: True, 10.0, "setpoint")
            # liveliness: the node, its subscription, its two publishers
            replies = list(ros.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=5.0))
            tokens = sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)
    finally:
        for sub in subs:
            sub.undeclare()
    first, second = status.items()[:2]
    assert str(s2.key_expr) == STATUS_KEY
    # byte for byte rosbags' encoding of std_msgs/String(data=<the status JSON>)
    want = bytes(typestore().serialize_cdr(
        typestore().types["std_msgs/msg/String"](data=body.decode()), "std_msgs/msg/String"))
    assert first.payload.to_bytes() == want
    assert typestore().deserialize_cdr(first.payload.to_bytes(), "std_msgs/msg/String").data \
        == body.decode()
    a1 = decode_attachment(first.attachment.to_bytes())
    a2 = decode_attachment(second.attachment.to_bytes())
    assert isinstance(a1, Attachment) and isinstance(a2, Attachment)
    assert (a1.sequence_number, a2.sequence_number) == (1, 2) and a1.gid == a2.gid
    assert abs(a1.source_timestamp_ns / 1e9 - t0) < 5.0
    assert len(first.attachment.to_bytes()) == 33
    tw = typestore().deserialize_cdr(sp.payload.to_bytes(), "geometry_msgs/msg/TwistStamped")
    assert (tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z) == (2.0, 1.0, 0.5)
    assert (tw.header.stamp.sec, tw.header.stamp.nanosec, tw.header.frame_id) == \
        (1_765_713_600, 500_000_000, "map")
    kinds = sorted(t.split("/")[5] for t in tokens)
    assert kinds == ["MP", "MP", "MS", "NN"], tokens
    assert any(t.endswith("/%apf%uav1%status/std_msgs::msg::dds_::String_/"
                          + PUBLISHED["std_msgs/msg/String"] + "/1:2:1,10:,:,:,,")
               for t in tokens)
    assert all(t.split("/")[2] == str(ours.zid()) for t in tokens)
