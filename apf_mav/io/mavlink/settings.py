"""The ``[mavlink]`` settings, with the connection string parsed once, at validation."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Self

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

Scheme = Literal["udpin", "udpout", "tcpout", "tcpin", "serial"]
Address = tuple[str, int]

# Default own component ids: MAV_COMP_ID_ONBOARD_COMPUTER for pymavlink, and MAVSDK's
# own choice as a companion.
DEFAULT_COMPID_PYMAVLINK = 191
DEFAULT_COMPID_MAVSDK = 195


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    """A parsed connection string.

    ``scheme``: udpin (listen), udpout (send to), tcpout (connect to), tcpin (listen),
    serial. For serial ``host`` is the device path and ``port`` the baud rate.
    """

    scheme: Scheme
    host: str
    port: int

    @property
    def datagram(self) -> bool:
        return self.scheme in ("udpin", "udpout")

    def mavsdk_url(self) -> str:
        """The URL in MAVSDK 4's own spelling (``tcp://`` is written ``tcpout://``)."""
        if self.scheme == "serial":
            return f"serial://{self.host}:{self.port}"
        return f"{self.scheme}://{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.mavsdk_url()


_URL_FORMS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT (= tcpout://), "
    "tcpin://HOST:PORT, serial:///dev/DEVICE:BAUD"
)
_SCHEMES: dict[str, Scheme] = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout",
                               "tcpout": "tcpout", "tcpin": "tcpin", "serial": "serial"}
_HOST_RE = re.compile(r"^[A-Za-z0-9.\-]*$")


def parse_connection_string(url: str) -> ConnectionSpec:
    """Parse a connection string as MAVSDK/MAVProxy users write it.

    Accepted: ``udpin://0.0.0.0:14540`` (listen), ``udpout://127.0.0.1:14580`` (send
    to), ``tcp://127.0.0.1:5760`` or ``tcpout://`` (connect to), ``tcpin://0.0.0.0:5760``
    (listen), ``serial:///dev/ttyACM0:921600``. ``udpin://:14540`` listens on all
    interfaces.

    Raises
    ------
    ValueError
        With the offending string and the accepted forms.
    """
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(f"bad connection string {url!r}: expected one of {_URL_FORMS}")
    raw_scheme, rest = url.split("://", 1)
    scheme = _SCHEMES.get(raw_scheme.lower())
    if scheme is None:
        raise ValueError(
            f"bad connection string {url!r}: unknown scheme {raw_scheme!r}; "
            f"expected one of {_URL_FORMS}")
    where, sep, number = rest.rpartition(":")
    if not sep or not number.isdigit():
        what = "a baud rate" if scheme == "serial" else "a port"
        raise ValueError(f"bad connection string {url!r}: missing {what} after the last ':'; "
                         f"expected one of {_URL_FORMS}")
    value = int(number)
    if scheme == "serial":
        if not where.startswith("/") or len(where) < 2:
            raise ValueError(f"bad connection string {url!r}: serial needs an absolute device "
                             "path, e.g. serial:///dev/ttyACM0:921600")
        if not 50 <= value <= 20_000_000:
            raise ValueError(f"bad connection string {url!r}: baud rate {value} out of range "
                             "50..20000000")
        return ConnectionSpec("serial", where, value)
    if not 1 <= value <= 65535:
        raise ValueError(f"bad connection string {url!r}: port {value} out of range 1..65535")
    if not _HOST_RE.match(where):
        raise ValueError(f"bad connection string {url!r}: bad host {where!r}")
    if not where:
        if scheme in ("udpout", "tcpout"):
            raise ValueError(f"bad connection string {url!r}: {raw_scheme} needs a host to "
                             "send to, e.g. udpout://127.0.0.1:14580")
        where = "0.0.0.0"
    return ConnectionSpec(scheme, where, value)


def parse_address(text: str) -> Address:
    """``HOST:PORT`` (an IPv4 address or name, port 1..65535); ValueError saying why."""
    host, sep, number = text.rpartition(":")
    if not sep or not host or not number.isdigit() or not _HOST_RE.match(host):
        raise ValueError(f"bad address {text!r}: expected HOST:PORT, e.g. 127.0.0.1:14580")
    port = int(number)
    if not 1 <= port <= 65535:
        raise ValueError(f"bad address {text!r}: port {port} out of range 1..65535")
    return host, port


class LinkSettings(BaseModel):
    """The ``[mavlink]`` table of the companion config (unknown keys refused).

    Fields
    ------
    backend: ``pymavlink`` (default; the only one that can sign) or ``mavsdk``.
    url: connection string, see :func:`parse_connection_string`; parsed once, at
        validation (:attr:`connection`). PX4 SITL's offboard API talks to
        ``udpin://0.0.0.0:14540``; ArduPilot SITL serves ``tcp://127.0.0.1:5760``.
    udp_peer: ``HOST:PORT`` of the autopilot for a ``udpin`` URL (pymavlink backend).
        Set: the link sends only there and hears only datagrams from there. Unset
        (default): the link talks to the address of the first valid heartbeat of the
        pinned autopilot and ignores every other address while that one is alive.
    target_sysid, target_compid: the autopilot this link pins to (1/1 by default).
    own_sysid: our system id (1: same system as the autopilot, as a companion should be).
    own_compid: our component id; default 191 (MAV_COMP_ID_ONBOARD_COMPUTER) for
        pymavlink and 195 for MAVSDK (MAVSDK's companion default).
    signing_key_file / signing_key_env: the MAVLink 2 signing key: a file holding 32 raw
        bytes or 64 hex digits, or the name of an environment variable holding 64 hex
        digits. At most one. Refused with the MAVSDK backend (MAVSDK cannot sign).
    link_id: the signing link id (0-255) put on every packet we sign.
    accept_unsigned: message names accepted unsigned while signing is on (e.g.
        ``["RADIO_STATUS"]``); they are counted and passed to log only, never used for
        telemetry, liveness or command ACKs. Default none.
    heartbeat_timeout_s: the autopilot is "alive" while its last (signed, if signing)
        heartbeat is younger than this.
    telemetry_max_age_s: a LOCAL_POSITION_NED older than this when it arrives, by the
        autopilot's own clock (see :mod:`apf_mav.io.mavlink.clock`), is dropped and
        counted (``telemetry_stale``): a backlog after a stall never becomes telemetry.
    command_timeout_s, command_retries: per-attempt ACK timeout and number of resends
        (MAVSDK's figures 0.5 s and 3 by default); in_progress_timeout_s: how long a
        command that answered IN_PROGRESS may take to give its final ACK.
    setpoint_watchdog_s: MAVSDK backend only: if ``send_velocity`` is not called for this
        long while offboard is active, the backend sets zero velocity and then hands over
        to the hold mode (MAVSDK would otherwise re-send the last setpoint forever).
    use_home_origin: when the autopilot sends no GPS_GLOBAL_ORIGIN, take the local
        origin HOME_POSITION implies (for global tracks); default on.
    origin_request_s: until GPS_GLOBAL_ORIGIN and HOME_POSITION are heard, ask for them
        (MAV_CMD_REQUEST_MESSAGE) this often; both autopilots send them only when they
        change (PX4 re-checks GPS_GLOBAL_ORIGIN at 0.1-1 Hz, ArduPilot on set), so a
        companion that starts later must ask. 0 = never ask.

    Build it with ``LinkSettings(...)`` or ``model_validate``; ``model_copy(update=...)``
    skips validation and would keep the old parsed URL.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["pymavlink", "mavsdk"] = "pymavlink"
    url: str = "udpin://0.0.0.0:14540"
    udp_peer: str | None = None
    target_sysid: int = Field(1, ge=1, le=255)
    target_compid: int = Field(1, ge=1, le=255)
    own_sysid: int = Field(1, ge=1, le=255)
    own_compid: int | None = Field(None, ge=1, le=255)
    signing_key_file: Path | None = None
    signing_key_env: str | None = Field(None, min_length=1, max_length=128)
    link_id: int = Field(0, ge=0, le=255)
    accept_unsigned: tuple[str, ...] = ()
    heartbeat_timeout_s: float = Field(3.0, gt=0.0, le=60.0)
    telemetry_max_age_s: float = Field(0.3, ge=0.02, le=10.0)
    command_timeout_s: float = Field(0.5, gt=0.0, le=10.0)
    command_retries: int = Field(3, ge=0, le=10)
    in_progress_timeout_s: float = Field(10.0, gt=0.0, le=120.0)
    setpoint_watchdog_s: float = Field(0.5, gt=0.0, le=10.0)
    use_home_origin: bool = True
    origin_request_s: float = Field(2.0, ge=0.0, le=60.0)

    _connection: ConnectionSpec = PrivateAttr()
    _peer: Address | None = PrivateAttr(default=None)

    @field_validator("url")
    @classmethod
    def _check_url(cls, v: str) -> str:
        parse_connection_string(v)
        return v

    @field_validator("udp_peer")
    @classmethod
    def _check_peer(cls, v: str | None) -> str | None:
        if v is not None:
            parse_address(v)
        return v

    @field_validator("accept_unsigned")
    @classmethod
    def _check_names(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for name in v:
            if not re.fullmatch(r"[A-Z0-9_]{2,50}", name):
                raise ValueError(f"{name!r} is not a MAVLink message name (e.g. RADIO_STATUS)")
        return v

    @model_validator(mode="after")
    def _check_and_parse(self) -> Self:
        if self.signing_key_file is not None and self.signing_key_env is not None:
            raise ValueError("give signing_key_file or signing_key_env, not both")
        if self.backend == "mavsdk" and self.signing_configured:
            raise ValueError(
                "MAVLink 2 signing is not available with backend 'mavsdk' (MAVSDK has no "
                "message signing): use backend = 'pymavlink' for a signed link, or remove "
                "signing_key_file/signing_key_env")
        if self.accept_unsigned and not self.signing_configured:
            raise ValueError("accept_unsigned only makes sense with a signing key configured")
        self._connection = parse_connection_string(self.url)
        if self.udp_peer is not None:
            if self._connection.scheme != "udpin":
                raise ValueError("udp_peer only applies to a udpin:// url (udpout:// already "
                                 "names the peer)")
            if self.backend == "mavsdk":
                raise ValueError("udp_peer is not available with backend 'mavsdk': use a "
                                 "udpout:// url to the autopilot instead")
            self._peer = parse_address(self.udp_peer)
        return self

    @property
    def connection(self) -> ConnectionSpec:
        """The parsed :attr:`url` (parsed once, when the settings were validated)."""
        return self._connection

    @property
    def peer(self) -> Address | None:
        """The parsed :attr:`udp_peer`, or None."""
        return self._peer

    @property
    def signing_configured(self) -> bool:
        return self.signing_key_file is not None or self.signing_key_env is not None

    @property
    def resolved_own_compid(self) -> int:
        if self.own_compid is not None:
            return self.own_compid
        return DEFAULT_COMPID_MAVSDK if self.backend == "mavsdk" else DEFAULT_COMPID_PYMAVLINK
