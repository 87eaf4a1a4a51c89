"""A ROS 2-typed goal drives the companion: the daemon in-process (its own Zenoh session and
pymavlink link, as ``apf-mav run`` opens them) against the mock PX4 over real UDP, and a
test "ROS 2 node" on another Zenoh session that speaks rmw_zenoh's wire format: it
publishes ``geometry_msgs/PoseStamped`` (ENU, REP 103) with the attachment on the topic's
key, and reads the companion's status (``std_msgs/String``) and setpoints
(``geometry_msgs/TwistStamped``), decoded by rosbags. The goal 3 m north, 2 m east of
home (ENU x = 2, y = 3) is reached."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import free_port, free_udp_port
from ros2_samples import PUBLISHED, RosNodePublisher, pose_stamped
from waiting import Feed

from apf_mav.companion.config import config_from_dict
from apf_mav.companion.service import Companion
from apf_mav.io.ros2.names import typestore
from apf_mav.io.zenoh_io import loopback_settings, open_session
from sitl.autopilot import MockAutopilot
from sitl.autopilot_config import AutopilotConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

DOMAIN = 5
GOAL_ENU = (2.0, 3.0, 0.0)
NS = "/uav1"
KEY = {t: f"{DOMAIN}/uav1/{name}/{t.replace('/msg/', '::msg::dds_::')}_/{PUBLISHED[t]}"
       for name, t in (("goal_pose", "geometry_msgs/msg/PoseStamped"),
                       ("status", "std_msgs/msg/String"),
                       ("setpoint", "geometry_msgs/msg/TwistStamped"))}


@pytest.fixture
def flight() -> Iterator[tuple[Feed[dict[str, Any]], Feed[Any], MockAutopilot]]:
    zport, uport = free_port(), free_udp_port()
    cfg = config_from_dict({
        "vehicle": {"name": "uav1"},
        "mavlink": {"url": f"udpin://127.0.0.1:{uport}"},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{zport}"], "connect": []},
        "engage": {"mode": "auto", "takeoff_altitude_m": 1.5},
        "status": {"rate_hz": 5.0},
        "ros2": {"enabled": True, "domain_id": DOMAIN, "namespace": NS,
                 "status_topic": "status", "setpoint_topic": "setpoint",
                 "subscribe": [{"topic": "goal_pose", "type": "geometry_msgs/msg/PoseStamped",
                                "role": "goal", "id": "goal", "frame": "enu"}]},
    }, env={})
    statuses: Feed[dict[str, Any]] = Feed()
    setpoints: Feed[Any] = Feed()
    stop = threading.Event()
    with MockAutopilot(AutopilotConfig(links=[f"udpout://127.0.0.1:{uport}"])) as ap, \
            Companion(cfg) as companion:
        runner = threading.Thread(target=companion.run, daemon=True)
        runner.start()
        with open_session(loopback_settings(connect=f"tcp/127.0.0.1:{zport}")) as ros:
            subs = [
                ros.declare_subscriber(KEY["std_msgs/msg/String"], lambda s: statuses.put(
                    json.loads(typestore().deserialize_cdr(s.payload.to_bytes(),
                                                         "std_msgs/msg/String").data))),
                ros.declare_subscriber(KEY["geometry_msgs/msg/TwistStamped"],
                                       lambda s: setpoints.put(typestore().deserialize_cdr(
                                           s.payload.to_bytes(),
                                           "geometry_msgs/msg/TwistStamped")))]
            node = RosNodePublisher(ros, KEY["geometry_msgs/msg/PoseStamped"])

            def feed() -> None:  # the ROS node's goal at 20 Hz
                while not stop.wait(0.05):
                    node.put(pose_stamped(*GOAL_ENU, time.time()))

            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            try:
                yield statuses, setpoints, ap
            finally:
                stop.set()
                feeder.join(2.0)
                companion.request_stop()
                runner.join(5.0)
                node.close()
                for sub in subs:
                    sub.undeclare()
        assert not runner.is_alive()


def test_a_ros2_pose_stamped_goal_is_flown_to(flight) -> None:  # type: ignore[no-untyped-def]
    statuses, setpoints, ap = flight
    engaged = statuses.wait_for(lambda s: s["state"] == "ENGAGED", 40.0, "ENGAGED (ROS status)")
    assert engaged["tracks"]["goal"] == 1 and engaged["rejected"]["role"] == 0
    near = statuses.wait_for(lambda s: s["state"] == "ENGAGED"
                             and (s["distance_to_goal_m"] or 99.0) < 0.5, 40.0, "at the goal")
    assert near["planner_mode"] == "field"
    truth = ap.truth()
    # ENU (x east 2, y north 3) is NED (north 3, east 2)
    assert np.hypot(truth.pos_ned_m[0] - 3.0, truth.pos_ned_m[1] - 2.0) < 0.7
    # the setpoints came out as TwistStamped in ENU: flying north-east, climbing first
    sp = setpoints.items()
    assert len(sp) > 20 and all(m.header.frame_id == "map" for m in sp)
    assert max(m.twist.linear.y for m in sp) > 0.2 and max(m.twist.linear.x for m in sp) > 0.1
