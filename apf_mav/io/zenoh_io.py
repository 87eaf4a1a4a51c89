"""Zenoh adapter: settings, sessions, the track subscriber and publisher, and the keys.

Eclipse Zenoh 1.x. The session is an embedded peer by default (no router needed); every
choice that matters for safety comes from :class:`ZenohSettings`: mode, connect and listen
endpoints, multicast scouting (off by default: a vehicle should talk to the endpoints it
was given, not to whatever answers on the LAN), TLS / mutual TLS, user-password
authentication and access control (passed through to Zenoh's own configuration).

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

import json
import logging
import os
import re
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

log = logging.getLogger(__name__)

_ENDPOINT = re.compile(r"^[a-z][a-z0-9+-]*/\S+$")
_CHUNK = re.compile(r"^[^/*$?#\s]+$")


class TlsSettings(BaseModel):
    """TLS and mutual TLS, passed to Zenoh's ``transport/link/tls`` (paths to PEM files).

    Use ``tls/host:port`` endpoints. With ``enable_mtls`` both sides present certificates
    signed by ``root_ca_certificate``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    root_ca_certificate: str | None = None
    listen_certificate: str | None = None
    listen_private_key: str | None = None
    connect_certificate: str | None = None
    connect_private_key: str | None = None
    enable_mtls: bool = False
    verify_name_on_connect: bool = True

    @model_validator(mode="after")
    def _pairs(self) -> TlsSettings:
        for side in ("listen", "connect"):
            cert, key = getattr(self, f"{side}_certificate"), getattr(self, f"{side}_private_key")
            if (cert is None) != (key is None):
                raise ValueError(f"tls: {side}_certificate and {side}_private_key go together")
        if self.enable_mtls and self.root_ca_certificate is None:
            raise ValueError("tls: enable_mtls needs root_ca_certificate")
        return self


class AuthSettings(BaseModel):
    """User-password authentication (Zenoh's ``transport/auth/usrpwd``).

    The connecting side gives ``user`` and the password, either inline (``password``) or,
    better, from an environment variable named by ``password_env``; the accepting side
    gives ``dictionary_file`` (lines of ``user:password``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    user: str | None = None
    password: str | None = Field(default=None, repr=False)
    password_env: str | None = None
    dictionary_file: str | None = None

    @model_validator(mode="after")
    def _consistent(self) -> AuthSettings:
        if self.password is not None and self.password_env is not None:
            raise ValueError("auth: give password or password_env, not both")
        has_password = self.password is not None or self.password_env is not None
        if (self.user is not None) != has_password:
            raise ValueError("auth: user and a password (password or password_env) go together")
        if self.user is None and self.dictionary_file is None:
            raise ValueError("auth: give user + password to connect, or dictionary_file to "
                             "accept, or both")
        return self

    def resolved_password(self) -> str | None:
        """The password, reading ``password_env`` now; raises ``ValueError`` if unset."""
        if self.password_env is None:
            return self.password
        value = os.environ.get(self.password_env)
        if value is None:
            raise ValueError(f"auth: environment variable {self.password_env} (password_env) "
                             "is not set")
        return value


class ZenohSettings(BaseModel):
    """How this process joins the Zenoh network.

    Attributes
    ----------
    mode : {'peer', 'client', 'router'}
        'peer' (default) embeds Zenoh; 'client' needs a router in ``connect``.
    connect, listen : list of str
        Endpoints such as ``tcp/127.0.0.1:7447`` or ``tls/host:7447``. A peer with
        scouting off meets others only through these. Empty ``listen`` means this
        process accepts no incoming connections.
    multicast_scouting : bool
        Discover peers by UDP multicast on the LAN. Off by default (explicit endpoints).
    tls, auth : optional
        See :class:`TlsSettings`, :class:`AuthSettings`.
    access_control : dict, optional
        Zenoh's ``access_control`` object, passed through unchanged (``enabled``,
        ``default_permission``, ``rules``, ``subjects``, ``policies``).
    zenoh_config_file : path, optional
        A native Zenoh JSON5 config loaded first; the fields above that are set
        explicitly are applied on top of it.
    prefix : str
        First chunk(s) of every key, default ``apf``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=list)
    listen: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    tls: TlsSettings | None = None
    auth: AuthSettings | None = None
    access_control: dict[str, Any] | None = None
    zenoh_config_file: Path | None = None
    prefix: str = "apf"

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for ep in value:
            if not _ENDPOINT.match(ep):
                raise ValueError(f"endpoint {ep!r} is not of the form <protocol>/<address>, "
                                 "e.g. tcp/127.0.0.1:7447")
        return value

    @field_validator("prefix")
    @classmethod
    def _prefix(cls, value: str) -> str:
        if not value or any(not _CHUNK.match(c) for c in value.split("/")):
            raise ValueError(f"prefix {value!r}: non-empty chunks separated by '/', without "
                             "wildcards, '$', '?', '#' or spaces")
        return value

    @model_validator(mode="after")
    def _client_needs_connect(self) -> ZenohSettings:
        if self.mode == "client" and not self.connect and not self.multicast_scouting:
            raise ValueError("mode 'client' needs a router endpoint in connect (or "
                             "multicast_scouting on)")
        return self


def loopback_settings(listen: str | Sequence[str] | None = None,
                      connect: str | Sequence[str] | None = None,
                      prefix: str = "apf") -> ZenohSettings:
    """Peer settings for tests and the demo: explicit 127.0.0.1 endpoints, scouting off.

    ``listen`` / ``connect`` take endpoints (``tcp/127.0.0.1:PORT``) or bare ports.
    """

    def eps(value: str | Sequence[str] | None) -> list[str]:
        items = [value] if isinstance(value, str | int) else list(value or [])
        return [f"tcp/127.0.0.1:{v}" if str(v).isdigit() else str(v) for v in items]

    return ZenohSettings(mode="peer", listen=eps(listen), connect=eps(connect),
                         multicast_scouting=False, prefix=prefix)


def _insert(conf: zenoh.Config, key: str, value: Any) -> None:
    conf.insert_json5(key, json.dumps(value))


def to_zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """Build the ``zenoh.Config`` for ``settings`` (Zenoh validates every key we set).

    Raises
    ------
    ValueError
        A password environment variable is unset, the native config file cannot be read,
        or Zenoh refuses a value (the message names the key).
    """
    from_file = settings.zenoh_config_file is not None
    try:
        conf = (zenoh.Config.from_file(str(settings.zenoh_config_file)) if from_file
                else zenoh.Config())
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh config file {settings.zenoh_config_file}: {exc}") from None
    given = settings.model_fields_set
    values: list[tuple[str, Any]] = []
    if not from_file or "mode" in given:
        values.append(("mode", settings.mode))
    if not from_file or "connect" in given:
        values.append(("connect/endpoints", settings.connect))
    if not from_file or "listen" in given:
        values.append(("listen/endpoints", settings.listen))
    if not from_file or "multicast_scouting" in given:
        values.append(("scouting/multicast/enabled", settings.multicast_scouting))
    if settings.tls is not None:
        for name, value in settings.tls.model_dump(exclude_none=True).items():
            values.append((f"transport/link/tls/{name}", value))
    if settings.auth is not None:
        auth = settings.auth
        for name, value in (("user", auth.user), ("password", auth.resolved_password()),
                            ("dictionary_file", auth.dictionary_file)):
            if value is not None:
                values.append((f"transport/auth/usrpwd/{name}", value))
    if settings.access_control is not None:
        values.append(("access_control", settings.access_control))
    for key, value in values:
        try:
            _insert(conf, key, value)
        except zenoh.ZError as exc:
            raise ValueError(f"zenoh config {key}: {exc}") from None
    return conf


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
                              f"{settings.listen}, connect {settings.connect}): {exc}") from None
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
