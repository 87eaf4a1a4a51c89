"""The ROS 2 bridge on the companion's Zenoh session: topics in as tracks, status and
setpoints out, in rmw_zenoh's layout (:mod:`apf_mav.io.ros2.names`) with its attachment
(:mod:`apf_mav.io.ros2.attachment`).

:class:`RosTrackInput` subscribes to each ``[[ros2.subscribe]]`` topic on ring channels
(Zenoh's threads never wait for us) and, on :meth:`~RosTrackInput.drain`, turns each CDR
sample into the v1 JSON track the companion's codec then judges like any other
(:mod:`apf_mav.io.ros2.messages`); samples that are not rmw_zenoh's (no or a malformed
attachment, another type hash, bad CDR) are counted by reason and never reach the codec.
The source key of a ROS track is the topic's data key with apf-mav's type hash.

:class:`RosOutput` publishes the status (``std_msgs/msg/String``) and the setpoints
(``geometry_msgs/msg/TwistStamped``), each sample with an attachment (sequence number
from 1, UNIX ns, the publisher's 16-byte GID), and declares the liveliness tokens of the
node, its publishers and its subscriptions.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
from typing import Any

import numpy as np
import zenoh

from apf_mav.io.ros2 import names
from apf_mav.io.ros2.attachment import Attachment, decode_attachment
from apf_mav.io.ros2.config import STRING, TWIST_STAMPED, Ros2Settings, Ros2Subscription
from apf_mav.io.ros2.messages import RosMessageError, setpoint_cdr, status_cdr, track_object

log = logging.getLogger(__name__)

#: what a ROS sample may be refused for before it reaches the codec
ROS_REJECT_REASONS = ("attachment", "type_hash", "cdr")
_HASH_UNKNOWN = "TypeHashNotSupported"  # what rmw_zenoh on Humble puts in the key


class RosPublisher:
    """One rmw_zenoh-style publisher: a Zenoh publisher plus its attachment state."""

    def __init__(self, session: zenoh.Session, key: str, gid_seed: str) -> None:
        self.key = key
        self.gid = hashlib.blake2b(gid_seed.encode(), digest_size=16).digest()
        self._seq = 0
        self._lock = threading.Lock()
        self._pub: Any = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP)

    def put(self, cdr: bytes) -> None:
        with self._lock:
            self._seq += 1
            att = Attachment(self._seq, time.time_ns(), self.gid).encode()
        self._pub.put(cdr, attachment=att)

    def close(self) -> None:
        self._pub.undeclare()


class _Liveliness:
    """rmw_zenoh's liveliness tokens of one node and its entities."""

    def __init__(self, session: zenoh.Session, settings: Ros2Settings) -> None:
        self._session, self._s = session, settings
        self._zid = str(session.zid())
        self._tokens: list[Any] = []
        self._next_id = 1
        if settings.liveliness:
            self._declare(names.node_token(settings.domain_id, self._zid, 0,
                                           settings.namespace, settings.node_name))

    def _declare(self, key: str) -> str:
        self._tokens.append(self._session.liveliness().declare_token(key))
        return key

    def entity(self, kind: str, topic: str, msgtype: str) -> str:
        """Declare (if enabled) the token of a publisher/subscription; returns its key."""
        s, eid = self._s, self._next_id
        self._next_id += 1
        key = names.entity_token(s.domain_id, self._zid, 0, eid, kind, s.namespace,
                                 s.node_name, topic, msgtype)
        return self._declare(key) if s.liveliness else key

    def close(self) -> None:
        for token in self._tokens:
            token.undeclare()
        self._tokens = []


class RosTrackInput:
    """Subscriptions to the configured topics; ``drain`` gives their tracks as JSON.

    ``rejected`` counts samples refused before the codec, by :data:`ROS_REJECT_REASONS`;
    ``received`` all samples taken from the rings.
    """

    def __init__(self, session: zenoh.Session, settings: Ros2Settings,
                 liveliness: _Liveliness | None = None) -> None:
        self.settings = settings
        self.rejected: dict[str, int] = dict.fromkeys(ROS_REJECT_REASONS, 0)
        self.received = 0
        self._subs: list[tuple[Ros2Subscription, str, str, Any]] = []
        self._logged = 0
        try:
            for sub in settings.subscribe:
                topic = settings.resolve(sub.topic)
                key = settings.source_key(sub)
                pattern = names.topic_key(settings.domain_id, topic, sub.type, "*")
                handle = session.declare_subscriber(
                    pattern, zenoh.handlers.RingChannel(settings.capacity))
                self._subs.append((sub, key, names.type_hash(sub.type), handle))
                if liveliness is not None:
                    liveliness.entity("MS", topic, sub.type)
        except BaseException:
            self.close()
            raise

    @property
    def keys(self) -> tuple[str, ...]:
        """The source keys of the tracks, one per subscription (in config order)."""
        return tuple(key for _, key, _, _ in self._subs)

    def drain(self, now_s: float) -> list[tuple[str, bytes, float]]:
        """Every sample since the last call as ``(source key, track JSON, now_s)``,
        oldest first per topic (at most ``capacity`` each). Never blocks."""
        out: list[tuple[str, bytes, float]] = []
        for sub, key, hash_, handle in self._subs:
            for _ in range(self.settings.capacity):
                sample = handle.try_recv()
                if sample is None:
                    break
                if sample.kind != zenoh.SampleKind.PUT:
                    continue
                self.received += 1
                payload = self._track(sub, hash_, sample)
                if payload is not None:
                    out.append((key, payload, now_s))
        return out

    def _track(self, sub: Ros2Subscription, hash_: str, sample: Any) -> bytes | None:
        got = str(sample.key_expr).rsplit("/", 1)[-1]
        if got not in (hash_, _HASH_UNKNOWN):
            return self._reject("type_hash", sample, f"type hash {got} (expected {hash_})")
        att = sample.attachment
        parsed = decode_attachment(None if att is None else att.to_bytes())
        if isinstance(parsed, str):
            return self._reject("attachment", sample, parsed)
        try:
            obj = track_object(sample.payload.to_bytes(), sub)
        except RosMessageError as exc:
            return self._reject("cdr", sample, str(exc))
        # NaN/inf stay as they are: the codec refuses them with its own reason
        return json.dumps(obj, separators=(",", ":")).encode()

    def _reject(self, reason: str, sample: Any, detail: str) -> bytes | None:
        self.rejected[reason] += 1
        self._logged += 1
        if self._logged <= 10 or self._logged % 100 == 0:
            log.warning("ROS 2 sample on %s not used (%s): %s", sample.key_expr, reason,
                        detail)
        return None

    def close(self) -> None:
        for _, _, _, handle in self._subs:
            handle.undeclare()
        self._subs = []


class RosOutput:
    """The status and setpoint publishers (those configured), with their tokens."""

    def __init__(self, session: zenoh.Session, settings: Ros2Settings,
                 liveliness: _Liveliness) -> None:
        self.settings = settings
        self.status: RosPublisher | None = None
        self.setpoint: RosPublisher | None = None
        for attr, topic, msgtype in (("status", settings.status_topic, STRING),
                                     ("setpoint", settings.setpoint_topic, TWIST_STAMPED)):
            if topic is not None:
                name = settings.resolve(topic)
                token = liveliness.entity("MP", name, msgtype)
                setattr(self, attr, RosPublisher(
                    session, names.topic_key(settings.domain_id, name, msgtype), token))

    def put(self, status_json: bytes) -> None:
        """Publish one status JSON as std_msgs/msg/String (the reporter's Publish sink)."""
        if self.status is not None:
            self.status.put(status_cdr(status_json))

    def publish_setpoint(self, vel_ned_m_s: np.ndarray, t_s: float) -> None:
        """Publish one setpoint as geometry_msgs/msg/TwistStamped stamped ``t_s``."""
        if self.setpoint is not None:
            s = self.settings
            self.setpoint.put(setpoint_cdr(vel_ned_m_s, t_s, s.setpoint_frame,
                                           s.setpoint_frame_id))

    def close(self) -> None:
        for pub in (self.status, self.setpoint):
            if pub is not None:
                pub.close()


class RosBridge:
    """Input, output and liveliness of one companion on one Zenoh session (a context
    manager; the caller owns the session)."""

    def __init__(self, session: zenoh.Session, settings: Ros2Settings) -> None:
        self.settings = settings
        self._live = _Liveliness(session, settings)
        try:
            self.input = RosTrackInput(session, settings, self._live)
            self.output = RosOutput(session, settings, self._live)
        except BaseException:
            self._live.close()
            raise

    def close(self) -> None:
        self.input.close()
        self.output.close()
        self._live.close()

    def __enter__(self) -> RosBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

