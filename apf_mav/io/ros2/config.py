"""The companion's ``[ros2]`` section: which ROS 2 topics carry tracks, what it publishes.

Typed, frozen, unknown keys refused, every name checked as a ROS 2 name. Example::

    [ros2]
    enabled = true
    domain_id = 0
    node_name = "apf_mav"
    namespace = "/"
    status_topic = "/apf/uav1/status"      # std_msgs/msg/String, the status JSON
    setpoint_topic = "/apf/uav1/setpoint"  # geometry_msgs/msg/TwistStamped
    setpoint_frame = "enu"                 # REP 103 world frame (or "ned")

    [[ros2.subscribe]]
    topic = "/apf/uav1/goal_pose"
    type = "geometry_msgs/msg/PoseStamped"
    role = "goal"
    id = "goal"
    frame = "enu"

    [[ros2.subscribe]]
    topic = "/perception/person1/odom"
    type = "nav_msgs/msg/Odometry"
    role = "obstacle"
    id = "person1"
    frame = "enu"
    radius_m = 0.5
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from apf_mav.estimation import bounds as B
from apf_mav.io.ros2.names import check_name, full_name, topic_key

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
STRING = "std_msgs/msg/String"
Frame = Literal["enu", "ned"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Ros2Subscription(_Strict):
    """One ``[[ros2.subscribe]]`` entry: a ROS 2 topic read as a track.

    ``frame``: the axes of the message's header frame: ``enu`` (REP 103: x east, y north,
    z up; ``map``/``odom`` frames) or ``ned`` (x north, y east, z down; PX4's ROS 2
    topics). Either way the frame's origin must be the autopilot's local origin (the
    message's position is used as local metres: publish in a frame that ``tf`` ties to
    it). ``twist_frame`` (Odometry): ``child`` (REP 103: the twist is in
    ``child_frame_id``, the body, rotated to the header frame by the pose's orientation)
    or ``header`` (the twist is already in the header frame). ``radius_m``: an
    obstacle's sphere radius (0: a point). ``position_std_m``, ``velocity_std_m_s``: the
    measurement noise; default the message's covariance (Odometry, when positive) or the
    estimation defaults.
    """

    topic: str
    type: Literal["geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry"] = \
        "geometry_msgs/msg/PoseStamped"
    role: Literal["goal", "obstacle"]
    id: Annotated[str, Field(min_length=1, max_length=64)]
    frame: Frame = "enu"
    twist_frame: Literal["child", "header"] = "child"
    radius_m: Annotated[float, Field(ge=0.0, le=B.MAX_RADIUS_M)] = 0.0
    position_std_m: Annotated[float, Field(ge=B.MIN_STD, le=B.MAX_POSITION_STD_M)] | None = None
    velocity_std_m_s: Annotated[float, Field(ge=B.MIN_STD,
                                             le=B.MAX_VELOCITY_STD_M_S)] | None = None

    @field_validator("topic")
    @classmethod
    def _topic(cls, v: str) -> str:
        return check_name(v)


class Ros2Settings(_Strict):
    """``[ros2]``: the bridge to ROS 2 nodes running rmw_zenoh (see the module docstring).

    ``domain_id`` (ROS_DOMAIN_ID, 0-232) is the first chunk of every key. The bridge uses
    the companion's own Zenoh session (``[zenoh]``): connect it to the ROS 2 side's router
    (``rmw_zenohd`` listens on ``tcp/<host>:7447``). ``status_topic``, ``setpoint_topic``:
    publish the status (``std_msgs/msg/String`` holding the status JSON) and each
    setpoint sent (``geometry_msgs/msg/TwistStamped``, ``header.frame_id`` =
    ``setpoint_frame_id``, linear velocity in ``setpoint_frame`` axes, angular zero);
    ``None`` = not published. ``liveliness``: declare rmw_zenoh's liveliness tokens for
    the node, its publishers and subscriptions, so ``ros2 node list`` / ``ros2 topic list``
    show them. ``capacity``: ring size per subscribed topic.
    """

    enabled: bool = False
    domain_id: Annotated[int, Field(ge=0, le=232)] = 0
    node_name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)] = \
        "apf_mav"
    namespace: str = "/"
    subscribe: tuple[Ros2Subscription, ...] = ()
    status_topic: str | None = None
    setpoint_topic: str | None = None
    setpoint_frame: Frame = "enu"
    setpoint_frame_id: Annotated[str, Field(min_length=1, max_length=64)] = "map"
    liveliness: bool = True
    capacity: Annotated[int, Field(ge=1, le=10_000)] = 64

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, v: str) -> str:
        if v != "/" and (not v.startswith("/") or v.endswith("/")):
            raise ValueError(f"namespace {v!r} must be '/' or '/name[/name...]'")
        return check_name(v, "namespace")

    @field_validator("status_topic", "setpoint_topic")
    @classmethod
    def _out_topic(cls, v: str | None) -> str | None:
        return None if v is None else check_name(v)

    @model_validator(mode="after")
    def _unique(self) -> Ros2Settings:
        seen: set[str] = set()
        for sub in self.subscribe:
            name = full_name(sub.topic, self.namespace)
            if name in seen:
                raise ValueError(f"subscribe: topic {name} is listed twice")
            seen.add(name)
        return self

    def resolve(self, topic: str) -> str:
        """The absolute name of ``topic`` in this node's namespace."""
        return full_name(topic, self.namespace)

    def source_key(self, sub: Ros2Subscription) -> str:
        """The source key of ``sub``'s tracks: its data key with apf-mav's type hash."""
        return topic_key(self.domain_id, self.resolve(sub.topic), sub.type)

    def goal_keys(self) -> frozenset[str]:
        """The source keys that may carry this vehicle's goal (none when disabled)."""
        if not self.enabled:
            return frozenset()
        return frozenset(self.source_key(s) for s in self.subscribe if s.role == "goal")
