"""ROS 2 over Zenoh without ROS: rmw_zenoh's keys, attachment and liveliness tokens, CDR by
rosbags (followed release: rmw_zenoh_cpp 0.2.5, ROS 2 Jazzy; see :mod:`.names`)."""

from apf_mav.io.ros2.bridge import RosBridge, RosOutput, RosTrackInput
from apf_mav.io.ros2.config import Ros2Settings, Ros2Subscription

__all__ = ["Ros2Settings", "Ros2Subscription", "RosBridge", "RosOutput", "RosTrackInput"]
