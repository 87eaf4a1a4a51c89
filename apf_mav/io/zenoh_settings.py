"""How a process joins Zenoh: :class:`ZenohSettings` (the ``[zenoh]`` table) and the
``zenoh.Config`` built from it.

Every choice that matters for safety comes from here: mode, connect and listen endpoints
(syntax and port ranges checked when the settings are validated), multicast scouting
(off by default: a vehicle talks to the endpoints it was given, not to whatever answers
on the LAN), TLS / mutual TLS, user-password authentication and access control (handed
to Zenoh's own configuration, which validates them), and two transport limits that
always apply:

- ``max_message_size`` (``transport/link/rx/max_message_size``, default 128 KiB): a
  fragmented message larger than this is dropped by Zenoh while it is reassembled, so a
  10 MB sample never reaches Python (issue 12 item 8: twenty of them cost 112 MB of RSS
  and a 320 ms stall). A track message is at most 64 KiB (the codec's limit).
- ``shared_memory`` (``transport/shared_memory/enabled``, default off): with it on, a
  process on the same machine hands large samples over in shared memory, past the size
  limit above.

:func:`apf_mav.io.zenoh_preflight.zenoh_problems` checks what Zenoh reads only when a
session opens (files, the access control's cross references, the password variable).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = ["DEFAULT_MAX_MESSAGE_SIZE", "AuthSettings", "TlsSettings", "ZenohSettings",
           "clean_zenoh_error", "endpoint_problem", "loopback_settings", "to_zenoh_config"]

DEFAULT_MAX_MESSAGE_SIZE = 131_072  # bytes: a track message is at most 65536 (the codec)
MIN_MAX_MESSAGE_SIZE = 65_536 + 4_096  # the codec's payload limit plus Zenoh's headers
MAX_MAX_MESSAGE_SIZE = 64 * 1024 * 1024

# Zenoh's link protocols (zenoh 1.x); those with a HOST:PORT address are port checked.
_PORTED = ("tcp", "udp", "tls", "quic", "ws")
_OTHER = ("unixsock-stream", "unixpipe", "vsock", "serial")
_HOST = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+|\*)$")
_CHUNK = re.compile(r"^[^/*$?#\s]+$")
_ZENOH_WHERE = re.compile(r"\s+at /\S+(:\d+)?\.?")


def clean_zenoh_error(exc: BaseException) -> str:
    """Zenoh's message without its Rust source locations (``at /root/.cargo/...``)."""
    text = _ZENOH_WHERE.sub("", str(exc)).strip()
    m = re.match(r'^Json5Err\(Message \{ msg: "(.*?)", location', text)
    return m.group(1).replace('\\"', '"') if m else text


def endpoint_problem(endpoint: str, listen: bool) -> str | None:
    """Why ``endpoint`` is not a Zenoh endpoint this process can use, or None.

    ``<protocol>/<address>[?metadata][#config]``; for tcp, udp, tls, quic and ws the
    address is ``HOST:PORT`` (an IPv4 address, a name, or ``[IPv6]``), port 1..65535
    (0 = any free port, on a listen endpoint only).
    """
    example = "e.g. tcp/127.0.0.1:7447"
    proto, sep, rest = endpoint.partition("/")
    if not sep or not proto or not rest:
        return f"{endpoint!r} is not of the form <protocol>/<address>, {example}"
    if proto not in _PORTED + _OTHER:
        return (f"{endpoint!r}: unknown protocol {proto!r} (Zenoh has "
                f"{', '.join(_PORTED + _OTHER)}), {example}")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if proto not in _PORTED:
        return None if address else f"{endpoint!r}: no address after '{proto}/'"
    host, colon, port = address.rpartition(":")
    if not colon or not host or not port.isdigit():
        return f"{endpoint!r}: the address must be HOST:PORT, {example}"
    if not _HOST.match(host):
        return f"{endpoint!r}: bad host {host!r} (an IPv4 address, a name or [IPv6])"
    low = 0 if listen else 1
    if not low <= int(port) <= 65535:
        return (f"{endpoint!r}: port {int(port)} is out of range {low}..65535 "
                f"({'0 = any free port; ' if listen else ''}{example})")
    return None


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
        Endpoints such as ``tcp/127.0.0.1:7447`` or ``tls/host:7447`` (see
        :func:`endpoint_problem`). A peer with scouting off meets others only through
        these. Empty ``listen`` means this process accepts no incoming connections.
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
    max_message_size : int
        Bytes; a larger message is dropped by Zenoh before it reaches Python (always
        applied, also over a native config file).
    shared_memory : bool
        Zenoh's shared-memory transport (off: a local process cannot hand over a sample
        past ``max_message_size``; always applied).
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
    max_message_size: Annotated[int, Field(ge=MIN_MAX_MESSAGE_SIZE,
                                           le=MAX_MAX_MESSAGE_SIZE)] = DEFAULT_MAX_MESSAGE_SIZE
    shared_memory: bool = False
    prefix: str = "apf"

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, value: list[str], info: Any) -> list[str]:
        for i, ep in enumerate(value):
            problem = endpoint_problem(ep, listen=info.field_name == "listen")
            if problem is not None:
                raise ValueError(f"{info.field_name}[{i}] {problem}")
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
        raise ValueError(f"zenoh config file {settings.zenoh_config_file}: "
                         f"{clean_zenoh_error(exc)}") from None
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
    values.append(("transport/link/rx/max_message_size", settings.max_message_size))
    values.append(("transport/shared_memory/enabled", settings.shared_memory))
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
            raise ValueError(f"zenoh config {key}: {clean_zenoh_error(exc)}") from None
    return conf
