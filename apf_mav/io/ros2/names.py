"""rmw_zenoh's names: topic key expressions, DDS type names, type hashes, liveliness tokens.

Followed release: **rmw_zenoh_cpp 0.2.5 (ROS 2 Jazzy)**; Kilted/Rolling (0.6.0 on) use the
same layout. From its source (``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``):

- data key: ``<domain_id>/<topic without leading/trailing '/'>/<dds type>/<type hash>``
  (``TopicInfo``'s ``topic_keyexpr_``), e.g.
  ``0/apf/uav1/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3...``;
- DDS type name ``<pkg>::msg::dds_::<Type>_`` (``type_support_common.cpp``);
- type hash ``RIHS01_<sha256 hex>`` of the type description (REP 2011), computed here by
  ``rosbags`` (``typestore.hash_rihs01``) from the Jazzy message definitions;
- liveliness token (for ``ros2 node list`` / ``ros2 topic list``):
  ``@ros2_lv/<domain>/<zid>/<nid>/<id>/<NN|MP|MS>/<enclave>/<namespace>/<node>`` and, for a
  publisher or subscription, ``/<topic>/<dds type>/<hash>/<qos>``, every name with '/'
  replaced by '%' (``mangle_name``); the QoS as
  ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
  <liveliness>,<lease s>,<ns>`` with empty fields meaning the default
  (``qos_to_keyexpr``).
"""

from __future__ import annotations

import re
from functools import cache
from typing import Any

from rosbags.typesys import Stores, get_typestore


@cache
def typestore() -> Any:
    """rosbags' Jazzy type store, built on first use (about 0.2 s: a daemon or a ``config
    check`` without a ``[ros2]`` section never pays it)."""
    return get_typestore(Stores.ROS2_JAZZY)
ADMIN_SPACE = "@ros2_lv"
#: RELIABLE (1), VOLATILE (2), KEEP_LAST (1), depth 10: rmw_qos_profile_default
QOS_RELIABLE_VOLATILE_10 = "1:2:1,10:,:,:,,"
_NAME = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def check_name(name: str, what: str = "topic") -> str:
    """A ROS 2 name (topic, namespace or node): ValueError if it is not one."""
    if name == "/" and what == "namespace":
        return name
    if not _NAME.match(name):
        raise ValueError(f"{what} {name!r} is not a ROS 2 name (letters, digits and '_' "
                         "in '/'-separated tokens, each starting with a letter or '_')")
    return name


def full_name(topic: str, namespace: str = "/") -> str:
    """The absolute topic name (``/ns/topic``) of a possibly relative ``topic``."""
    check_name(topic)
    if topic.startswith("/"):
        return topic
    return namespace.rstrip("/") + "/" + topic


def dds_type(msgtype: str) -> str:
    """``geometry_msgs/msg/PoseStamped`` -> ``geometry_msgs::msg::dds_::PoseStamped_``."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@cache
def type_hash(msgtype: str) -> str:
    """The RIHS01 hash of a message type (rosbags, Jazzy definitions)."""
    return str(typestore().hash_rihs01(msgtype))


def topic_key(domain_id: int, topic: str, msgtype: str, hash_: str | None = None) -> str:
    """The data key expression rmw_zenoh uses for ``topic`` of ``msgtype``."""
    return (f"{domain_id}/{topic.strip('/')}/{dds_type(msgtype)}/"
            f"{type_hash(msgtype) if hash_ is None else hash_}")


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: '/' -> '%'."""
    return name.replace("/", "%")


def node_token(domain_id: int, zid: str, nid: int, namespace: str, node: str,
               enclave: str = "/") -> str:
    """The node's liveliness token (entity ``NN``; its id is the node id)."""
    return (f"{ADMIN_SPACE}/{domain_id}/{zid}/{nid}/{nid}/NN/{mangle(enclave)}/"
            f"{mangle(namespace)}/{node}")


def entity_token(domain_id: int, zid: str, nid: int, eid: int, kind: str, namespace: str,
                 node: str, topic: str, msgtype: str, qos: str = QOS_RELIABLE_VOLATILE_10,
                 enclave: str = "/") -> str:
    """A publisher's (``MP``) or subscription's (``MS``) liveliness token."""
    if kind not in ("MP", "MS"):
        raise ValueError(f"entity kind {kind!r}: expected 'MP' or 'MS'")
    return (f"{ADMIN_SPACE}/{domain_id}/{zid}/{nid}/{eid}/{kind}/{mangle(enclave)}/"
            f"{mangle(namespace)}/{node}/{mangle(topic)}/{dds_type(msgtype)}/"
            f"{type_hash(msgtype)}/{qos}")
