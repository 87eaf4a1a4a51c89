"""Zenoh adapter: sessions, the track subscriber and publisher, and the keys.

Eclipse Zenoh 1.x. The session is an embedded peer by default (no router needed); every
choice that matters for safety comes from :class:`ZenohSettings`
(:mod:`apf_mav.io.zenoh_settings`, re-exported here): mode, endpoints, scouting (off by
default), TLS / mutual TLS, user-password authentication, access control, and the
transport's message-size cap.

Threading contract: :class:`TrackSubscriber` puts samples into a Zenoh ``RingChannel``, so
Zenoh's network threads never wait for a slow consumer, and when the consumer falls
behind the *oldest* samples are dropped, never the newest. The consumer calls
:meth:`TrackSubscriber.drain` from its own loop; nothing runs in a Zenoh callback.

Keys (``../shared/DESIGN.md``), prefix default ``apf``::

    apf/<vehicle>/goal          goal track(s) this vehicle follows
    apf/world/obstacles/**      shared obstacle tracks
    apf/fleet/<vehicle>/state   each companion's own vehicle, as a track
    apf/<vehicle>/status        companion status JSON, about 1 Hz
    apf/<vehicle>/command       operator commands
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Sequence
from types import TracebackType
from typing import Any

import zenoh

from apf_mav.io.zenoh_settings import (
    AuthSettings,
    TlsSettings,
    ZenohSettings,
    clean_zenoh_error,
    loopback_settings,
    to_zenoh_config,
)

__all__ = ["AuthSettings", "TlsSettings", "TrackPublisher", "TrackSubscriber",
           "ZenohSettings", "key_command", "key_fleet_all", "key_fleet_state", "key_goal",
           "key_obstacle", "key_obstacles", "key_status", "loopback_settings",
           "open_session", "publish", "to_zenoh_config"]

log = logging.getLogger(__name__)

_CHUNK = re.compile(r"^[^/*$?#\s]+$")


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a Zenoh session; use it as a context manager so it is always closed.

    >>> with open_session(loopback_settings(listen=7447)) as session:  # doctest: +SKIP
    ...     ...
    """
    conf = to_zenoh_config(settings)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ConnectionError(f"cannot open the Zenoh session ({settings.mode}, listen "
                              f"{settings.listen}, connect {settings.connect}): "
                              f"{clean_zenoh_error(exc)}") from None
    log.info("zenoh session %s open (%s; listen %s; connect %s; multicast scouting %s)",
             session.zid(), settings.mode, settings.listen, settings.connect,
             "on" if settings.multicast_scouting else "off")
    return session


# ---------------------------------------------------------------------- keys
def _chunk(name: str, what: str) -> str:
    if not _CHUNK.match(name):
        raise ValueError(f"{what} {name!r} must be one key chunk: no '/', wildcards, '$', "
                         "'?', '#' or spaces")
    return name


def key_goal(prefix: str, vehicle: str) -> str:
    """``<prefix>/<vehicle>/goal``."""
    return f"{prefix}/{_chunk(vehicle, 'vehicle')}/goal"


def key_obstacles(prefix: str) -> str:
    """``<prefix>/world/obstacles/**`` (subscribe)."""
    return f"{prefix}/world/obstacles/**"


def key_obstacle(prefix: str, track_id: str) -> str:
    """``<prefix>/world/obstacles/<id>`` (publish one obstacle)."""
    return f"{prefix}/world/obstacles/{_chunk(track_id, 'track id')}"


def key_fleet_state(prefix: str, vehicle: str) -> str:
    """``<prefix>/fleet/<vehicle>/state``."""
    return f"{prefix}/fleet/{_chunk(vehicle, 'vehicle')}/state"


def key_fleet_all(prefix: str) -> str:
    """``<prefix>/fleet/*/state``: every vehicle's state (filter out your own)."""
    return f"{prefix}/fleet/*/state"


def key_status(prefix: str, vehicle: str) -> str:
    """``<prefix>/<vehicle>/status``."""
    return f"{prefix}/{_chunk(vehicle, 'vehicle')}/status"


def key_command(prefix: str, vehicle: str) -> str:
    """``<prefix>/<vehicle>/command``."""
    return f"{prefix}/{_chunk(vehicle, 'vehicle')}/command"


# ------------------------------------------------------- subscriber/publisher
Received = tuple[str, bytes, float]


class TrackSubscriber:
    """Subscribes to key expressions through bounded ring channels.

    Parameters
    ----------
    session : zenoh.Session
    keyexprs : sequence of str
        One Zenoh subscriber each, every one with its own ring of ``capacity`` samples.
    capacity : int
        Samples kept per key expression between drains; when full, the oldest is dropped.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, session: zenoh.Session, keyexprs: Sequence[str],
                 capacity: int = 1024) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if isinstance(keyexprs, str):
            keyexprs = [keyexprs]
        self.capacity = capacity
        self.keyexprs = tuple(keyexprs)
        self._subs: list[Any] = []
        try:
            for k in self.keyexprs:
                self._subs.append(session.declare_subscriber(
                    k, zenoh.handlers.RingChannel(capacity)))
        except zenoh.ZError as exc:
            self.close()
            raise ValueError(f"cannot subscribe to {k!r}: {exc}") from None

    def drain(self, max_per_key: int | None = None) -> list[Received]:
        """Everything received since the last call, oldest first per key expression.

        Returns a list of ``(key, payload, recv_time_s)``; ``recv_time_s`` is the UNIX
        time of this drain (an upper bound of the arrival time). Takes at most
        ``max_per_key`` samples (default: the capacity) per key expression, so a flood
        cannot keep the caller here. Never blocks. Delete samples are skipped.
        """
        limit = self.capacity if max_per_key is None else max_per_key
        now = time.time()
        out: list[Received] = []
        for sub in self._subs:
            for _ in range(limit):
                sample = sub.try_recv()
                if sample is None:
                    break
                if sample.kind == zenoh.SampleKind.PUT:
                    out.append((str(sample.key_expr), sample.payload.to_bytes(), now))
        return out

    def close(self) -> None:
        """Undeclare the subscribers (idempotent)."""
        for sub in self._subs:
            sub.undeclare()
        self._subs = []

    def __enter__(self) -> TrackSubscriber:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class TrackPublisher:
    """Publishes payloads (v1 track messages, status JSON) on one key.

    Parameters
    ----------
    session : zenoh.Session
    key : str
    block : bool
        Congestion control: ``False`` (default) drops a sample when Zenoh's queue is full
        (fresh data matters more than old); ``True`` waits instead.
    """

    def __init__(self, session: zenoh.Session, key: str, block: bool = False) -> None:
        congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.key = key
        self._matched = threading.Event()
        self._pub: Any = session.declare_publisher(key, congestion_control=congestion)
        self._listener = self._pub.declare_matching_listener(self._on_matching)
        if _is_matching(self._pub.matching_status):
            self._matched.set()

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        # Runs on a Zenoh thread: only set or clear a flag.
        if _is_matching(status):
            self._matched.set()
        else:
            self._matched.clear()

    @property
    def matched(self) -> bool:
        """True while at least one subscriber matches the key."""
        return self._matched.is_set()

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until a subscriber matches (True) or ``timeout_s`` passes (False)."""
        return self._matched.wait(timeout_s)

    def put(self, payload: bytes) -> None:
        if self._pub is None:
            raise RuntimeError(f"publisher on {self.key!r} is closed")
        self._pub.put(payload)

    def close(self) -> None:
        """Undeclare the publisher (idempotent)."""
        if self._pub is not None:
            self._listener.undeclare()
            self._pub.undeclare()
            self._pub = None

    def __enter__(self) -> TrackPublisher:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _is_matching(status: Any) -> bool:
    """``Publisher.matching_status`` is a ``MatchingStatus`` in zenoh 1.10 (a bool in its
    stub); accept both."""
    return bool(status if isinstance(status, bool) else status.matching)


def publish(session: zenoh.Session, key: str, payload: bytes) -> None:
    """One-off put (for occasional messages; use :class:`TrackPublisher` for streams)."""
    session.put(key, payload)
