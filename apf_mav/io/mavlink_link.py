"""The companion's MAVLink link: one small interface, two backends (pymavlink, MAVSDK).

The daemon codes to :class:`VehicleLink` only and builds a link with
:func:`connect_link` from a validated :class:`LinkSettings`.

Threading contract (both backends)
----------------------------------
- Each link owns its receive machinery (a thread for pymavlink, MAVSDK's own threads for
  MAVSDK) that keeps :meth:`VehicleLink.telemetry` fresh; ``telemetry()`` never blocks.
- ``send_velocity`` and ``send_heartbeat`` are meant to be called from the daemon's loop
  itself, every tick; they never wait on the network.
- Commands come in two forms: ``*_async(...)`` returns a
  :class:`concurrent.futures.Future` resolving to a :class:`CommandResult` (never raising:
  a lost ACK is a result with ``result=None``), so the loop keeps streaming setpoints while
  a mode change is in flight; the plain form blocks until the final ACK or the timeout
  (about ``command_timeout_s * (1 + command_retries)`` plus any IN_PROGRESS wait).
- All public methods are thread-safe.

Commands (decided here)
-----------------------
- pymavlink: COMMAND_LONG to (target_sysid, target_compid); the ACK is matched on the
  command id *and* the sender being the pinned autopilot. No ACK within
  ``command_timeout_s`` -> resent with ``confirmation`` + 1, up to ``command_retries``
  times (0.5 s, 3: MAVSDK's figures), then a result with ``result=None`` ("no ACK").
  IN_PROGRESS stops the resends and waits up to ``in_progress_timeout_s`` for the final
  ACK. One outstanding command per command id: sending the same id again supersedes the
  first (its future resolves with ``result=None``, "superseded"), so a hold request is
  never queued behind a stuck mode change. Retries are driven by the receive thread
  (50 ms granularity); done-callbacks run on that thread: keep them short.
- MAVSDK: its own retries (0.5 s, 3) inside its blocking calls, run on a 2-thread pool.
- Every ``*_async`` returns a Future that always resolves (close() resolves what is left
  with "link closed"); ``result()`` never raises.
- PX4 may answer OFFBOARD with TEMPORARILY_REJECTED until setpoints have streamed long
  enough: the caller keeps streaming and asks again.

Safety contracts
----------------
- ``send_velocity`` refuses non-finite values and wrong shapes with ``ValueError`` and
  sends nothing; it never sends acceleration to an ArduPilot rover (PROTOCOL.md: Rover
  rejects setpoints whose acceleration bits are not all "ignore").
- The autopilot is pinned by ``target_sysid``/``target_compid``: traffic from any other
  system never updates telemetry nor resolves a command.
- With a signing key configured (pymavlink backend only), everything sent is signed and
  only correctly signed traffic from the pinned autopilot counts for telemetry, liveness
  and ACKs (see :mod:`apf_mav.io.signing`).
"""

from __future__ import annotations

import re
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, Self, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from apf_mav.io import modes

# MAV_RESULT (common.xml)
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6
MAV_RESULT_NAMES = {
    0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
    5: "IN_PROGRESS", 6: "CANCELLED",
}

# MAV_CMD numbers the link uses.
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_FORCE_MAGIC = 21196.0

# Default own component ids: MAV_COMP_ID_ONBOARD_COMPUTER for pymavlink, and MAVSDK's
# own choice as a companion (MAV_COMP_ID_PATHPLANNER).
DEFAULT_COMPID_PYMAVLINK = 191
DEFAULT_COMPID_MAVSDK = 195


class LinkError(RuntimeError):
    """The link could not be opened or was used after close (message says why)."""


# --------------------------------------------------------------------------------------
# Connection strings
# --------------------------------------------------------------------------------------

Scheme = Literal["udpin", "udpout", "tcpout", "tcpin", "serial"]


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    """A parsed connection string.

    ``scheme``: udpin (listen), udpout (send to), tcpout (connect to), tcpin (listen),
    serial. For serial ``host`` is the device path and ``port`` the baud rate.
    """

    scheme: Scheme
    host: str
    port: int

    def mavsdk_url(self) -> str:
        """The URL in MAVSDK 4's own spelling (``tcp://`` is written ``tcpout://``)."""
        if self.scheme == "serial":
            return f"serial://{self.host}:{self.port}"
        return f"{self.scheme}://{self.host}:{self.port}"

    def mavutil_device(self) -> str:
        """The device string pymavlink's ``mavlink_connection`` expects (serial: path)."""
        if self.scheme == "serial":
            return self.host
        prefix = {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcp", "tcpin": "tcpin"}
        return f"{prefix[self.scheme]}:{self.host}:{self.port}"


_URL_FORMS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT (= tcpout://), "
    "tcpin://HOST:PORT, serial:///dev/DEVICE:BAUD"
)
_SCHEMES = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpout": "tcpout",
            "tcpin": "tcpin", "serial": "serial"}
_HOST_RE = re.compile(r"^[A-Za-z0-9.\-]*$")


def parse_connection_string(url: str) -> ConnectionSpec:
    """Parse a connection string as MAVSDK/MAVProxy users write it.

    Accepted: ``udpin://0.0.0.0:14540`` (listen; replies go to whoever talks),
    ``udpout://127.0.0.1:14580`` (send to), ``tcp://127.0.0.1:5760`` or ``tcpout://``
    (connect to), ``tcpin://0.0.0.0:5760`` (listen), ``serial:///dev/ttyACM0:921600``.
    ``udpin://:14540`` listens on all interfaces.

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
    return ConnectionSpec(scheme, where, value)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------

class LinkSettings(BaseModel):
    """The ``[mavlink]`` table of the companion config (unknown keys refused).

    Fields
    ------
    backend: ``pymavlink`` (default; the only one that can sign) or ``mavsdk``.
    url: connection string, see :func:`parse_connection_string`. PX4 SITL's offboard API
        talks to ``udpin://0.0.0.0:14540``; ArduPilot SITL serves ``tcp://127.0.0.1:5760``.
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
    command_timeout_s, command_retries: per-attempt ACK timeout and number of resends
        (MAVSDK's figures 0.5 s and 3 by default); in_progress_timeout_s: how long a
        command that answered IN_PROGRESS may take to give its final ACK.
    setpoint_watchdog_s: MAVSDK backend only: if ``send_velocity`` is not called for this
        long while offboard is active, the backend sets zero velocity and then hands over
        to the hold mode (MAVSDK would otherwise re-send the last setpoint forever).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["pymavlink", "mavsdk"] = "pymavlink"
    url: str = "udpin://0.0.0.0:14540"
    target_sysid: int = Field(1, ge=1, le=255)
    target_compid: int = Field(1, ge=1, le=255)
    own_sysid: int = Field(1, ge=1, le=255)
    own_compid: int | None = Field(None, ge=1, le=255)
    signing_key_file: Path | None = None
    signing_key_env: str | None = Field(None, min_length=1, max_length=128)
    link_id: int = Field(0, ge=0, le=255)
    accept_unsigned: tuple[str, ...] = ()
    heartbeat_timeout_s: float = Field(3.0, gt=0.0, le=60.0)
    command_timeout_s: float = Field(0.5, gt=0.0, le=10.0)
    command_retries: int = Field(3, ge=0, le=10)
    in_progress_timeout_s: float = Field(10.0, gt=0.0, le=120.0)
    setpoint_watchdog_s: float = Field(0.5, gt=0.0, le=10.0)

    @field_validator("url")
    @classmethod
    def _check_url(cls, v: str) -> str:
        parse_connection_string(v)
        return v

    @field_validator("accept_unsigned")
    @classmethod
    def _check_names(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for name in v:
            if not re.fullmatch(r"[A-Z0-9_]{2,50}", name):
                raise ValueError(f"{name!r} is not a MAVLink message name (e.g. RADIO_STATUS)")
        return v

    @model_validator(mode="after")
    def _check_signing(self) -> Self:
        if self.signing_key_file is not None and self.signing_key_env is not None:
            raise ValueError("give signing_key_file or signing_key_env, not both")
        if self.backend == "mavsdk" and self.signing_configured:
            raise ValueError(
                "MAVLink 2 signing is not available with backend 'mavsdk' (MAVSDK has no "
                "message signing): use backend = 'pymavlink' for a signed link, or remove "
                "signing_key_file/signing_key_env")
        if self.accept_unsigned and not self.signing_configured:
            raise ValueError("accept_unsigned only makes sense with a signing key configured")
        return self

    @property
    def signing_configured(self) -> bool:
        return self.signing_key_file is not None or self.signing_key_env is not None

    @property
    def resolved_own_compid(self) -> int:
        if self.own_compid is not None:
            return self.own_compid
        return DEFAULT_COMPID_MAVSDK if self.backend == "mavsdk" else DEFAULT_COMPID_PYMAVLINK

    @property
    def connection(self) -> ConnectionSpec:
        return parse_connection_string(self.url)


# --------------------------------------------------------------------------------------
# What crosses the seam
# --------------------------------------------------------------------------------------

Dialect = Literal["px4", "ardupilot", "unknown"]
VehicleKind = Literal["multicopter", "rover", "other"]


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The pinned autopilot's latest state, as the link last heard it.

    Attributes
    ----------
    time_s: ``time.monotonic()`` when the latest position/velocity sample arrived.
    pos_ned_m, vel_ned_m_s: (3,) local NED position (m) and velocity (m/s), from
        LOCAL_POSITION_NED (pymavlink) or MAVSDK's position_velocity_ned.
    armed: MAV_MODE_FLAG_SAFETY_ARMED of the last heartbeat.
    mode: mode name from :mod:`apf_mav.io.modes` (``UNKNOWN(<n>)`` if not in the table).
    custom_mode: HEARTBEAT.custom_mode as sent.
    landed: True on the ground, False in the air, None unknown (EXTENDED_SYS_STATE).
    dialect: ``px4`` | ``ardupilot`` | ``unknown`` (HEARTBEAT.autopilot).
    vehicle: ``multicopter`` | ``rover`` | ``other`` (HEARTBEAT.type); mav_type the raw.
    sysid, compid: the autopilot's ids (always the pinned ones).
    heartbeat_age_s: seconds since the last accepted heartbeat, at the ``telemetry()`` call.
    position_age_s: seconds since ``time_s``, at the ``telemetry()`` call.
    home_alt_amsl_m: home altitude AMSL (m) from HOME_POSITION, None until heard.
    """

    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    armed: bool
    mode: str
    custom_mode: int
    landed: bool | None
    dialect: Dialect
    vehicle: VehicleKind
    mav_type: int
    sysid: int
    compid: int
    heartbeat_age_s: float
    position_age_s: float
    home_alt_amsl_m: float | None = None


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The outcome of one COMMAND_LONG (or MAVSDK action).

    ``result`` is the final MAV_RESULT, or None when no final ACK came (timeout, link
    closed, superseded by the same command sent again); ``detail`` says which.
    """

    command: int
    result: int | None
    attempts: int
    elapsed_s: float
    detail: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED

    @property
    def timed_out(self) -> bool:
        return self.result is None

    @property
    def result_name(self) -> str:
        if self.result is None:
            return "NO_ACK"
        return MAV_RESULT_NAMES.get(self.result, str(self.result))


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters since the link opened (a snapshot)."""

    sent: int = 0
    received: int = 0
    setpoints_sent: int = 0
    heartbeats_sent: int = 0
    commands_sent: int = 0
    command_timeouts: int = 0
    foreign: int = 0
    bad_data: int = 0
    signed_ok: int = 0
    signed_bad: int = 0
    unsigned_rejected: int = 0
    unsigned_accepted: int = 0
    watchdog_trips: int = 0
    extra: dict[str, int] = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# The interface
# --------------------------------------------------------------------------------------

@runtime_checkable
class VehicleLink(Protocol):
    """A MAVLink link to one pinned autopilot (see the module docstring for threading)."""

    settings: LinkSettings

    def telemetry(self) -> Telemetry | None:
        """The latest state, or None before the first heartbeat and position. Non-blocking."""
        ...

    def wait_autopilot(self, timeout_s: float) -> bool:
        """Block until the pinned autopilot's heartbeat and a position have been heard."""
        ...

    def autopilot_alive(self) -> bool:
        """True while the last accepted heartbeat is younger than heartbeat_timeout_s."""
        ...

    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      ) -> None:
        """Send one local-NED velocity setpoint (m/s), with acceleration feed-forward
        (m/s^2) where the dialect takes it (never to an ArduPilot rover). type_mask 3527
        (velocity only) or 3079 (velocity + acceleration). ValueError on a non-finite
        value or a shape other than (3,); nothing is sent then."""
        ...

    def stop_setpoints(self) -> None:
        """Stop any setpoint re-sending the backend does by itself (MAVSDK re-sends the
        last one at 20 Hz), without changing the mode; no-op for pymavlink. Call it when
        someone else took the mode: after it nothing leaves until the next send_velocity."""
        ...

    def send_heartbeat(self, state_ok: bool) -> None:
        """One HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER (MAV_STATE_ACTIVE if state_ok,
        else MAV_STATE_CRITICAL). Call it from the control loop, about 1 Hz."""
        ...

    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        """COMMAND_LONG to the pinned autopilot with retries; never raises."""
        ...

    def command(self, command: int, params: tuple[float, ...] = ()) -> CommandResult:
        """Blocking :meth:`send_command_async`."""
        ...

    def arm_async(self, force: bool = False) -> Future[CommandResult]: ...
    def disarm_async(self, force: bool = False) -> Future[CommandResult]: ...
    def set_mode_async(self, name: str) -> Future[CommandResult]: ...
    def takeoff_async(self, alt_m: float) -> Future[CommandResult]: ...
    def land_async(self) -> Future[CommandResult]: ...
    def offboard_start_async(self) -> Future[CommandResult]: ...
    def offboard_stop_async(self) -> Future[CommandResult]: ...

    def arm(self, force: bool = False) -> CommandResult: ...
    def disarm(self, force: bool = False) -> CommandResult: ...
    def set_mode(self, name: str) -> CommandResult: ...
    def takeoff(self, alt_m: float) -> CommandResult: ...
    def land(self) -> CommandResult: ...
    def offboard_start(self) -> CommandResult: ...
    def offboard_stop(self) -> CommandResult: ...

    @property
    def stats(self) -> LinkStats: ...

    def close(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(self, *exc: object) -> None: ...


# --------------------------------------------------------------------------------------
# Helpers shared by the backends
# --------------------------------------------------------------------------------------

@dataclass(slots=True)
class LinkState:
    """What a backend has heard from the pinned autopilot (mutable; the backend's lock
    guards it). Times are ``time.monotonic()`` seconds."""

    hb_time_s: float | None = None
    custom_mode: int = 0
    base_mode: int = 0
    autopilot: int = 0
    mav_type: int = 0
    pos_time_s: float | None = None
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    landed: bool | None = None
    home_alt_amsl_m: float | None = None

    def snapshot(self, settings: LinkSettings, now_s: float) -> Telemetry | None:
        """The frozen Telemetry for ``now_s``; None until a heartbeat and a position."""
        if self.hb_time_s is None or self.pos_time_s is None:
            return None
        dialect, vehicle = dialect_of(self.autopilot), vehicle_of(self.mav_type)
        table_kind = "rover" if vehicle == "rover" else "multicopter"
        mode = (modes.mode_name(dialect, table_kind, self.custom_mode)
                if dialect != "unknown" else f"UNKNOWN({self.custom_mode})")
        return Telemetry(
            time_s=self.pos_time_s, pos_ned_m=np.array(self.pos, dtype=float),
            vel_ned_m_s=np.array(self.vel, dtype=float),
            armed=bool(self.base_mode & modes.MAV_MODE_FLAG_SAFETY_ARMED), mode=mode,
            custom_mode=self.custom_mode, landed=self.landed, dialect=dialect,
            vehicle=vehicle, mav_type=self.mav_type, sysid=settings.target_sysid,
            compid=settings.target_compid, heartbeat_age_s=now_s - self.hb_time_s,
            position_age_s=now_s - self.pos_time_s, home_alt_amsl_m=self.home_alt_amsl_m)


class AutopilotStateView:
    """Telemetry and liveness read from a backend's :class:`LinkState`.

    A backend sets ``self._state`` and ``self._state_cond`` (the Condition its receive
    thread holds while it updates the state and notifies) and ``self.settings``.
    """

    settings: LinkSettings
    _state: LinkState
    _state_cond: threading.Condition

    def telemetry(self) -> Telemetry | None:
        now = time.monotonic()
        with self._state_cond:
            return self._state.snapshot(self.settings, now)

    def wait_autopilot(self, timeout_s: float) -> bool:
        with self._state_cond:
            return self._state_cond.wait_for(
                lambda: self._state.hb_time_s is not None and self._state.pos_time_s is not None,
                timeout=timeout_s)

    def autopilot_alive(self) -> bool:
        with self._state_cond:
            hb = self._state.hb_time_s
        return hb is not None and time.monotonic() - hb < self.settings.heartbeat_timeout_s

    def _dialect_vehicle(self) -> tuple[str, str] | None:
        """(dialect, vehicle) from the autopilot's heartbeat; None before the first."""
        with self._state_cond:
            if self._state.hb_time_s is None:
                return None
            return dialect_of(self._state.autopilot), vehicle_of(self._state.mav_type)


class BlockingCommands:
    """The blocking forms of the commands, built on a backend's ``*_async`` ones.

    Each waits for the future the async form returns; that future always resolves (an
    ACK, a timeout after the retries, or the link closing), so none of these can hang.
    Backends inherit this and implement the ``*_async`` methods.
    """

    def send_command_async(self, command: int, params: tuple[float, ...] = ()
                           ) -> Future[CommandResult]:
        raise NotImplementedError

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        raise NotImplementedError

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        raise NotImplementedError

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        raise NotImplementedError

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        raise NotImplementedError

    def land_async(self) -> Future[CommandResult]:
        raise NotImplementedError

    def offboard_start_async(self) -> Future[CommandResult]:
        raise NotImplementedError

    def offboard_stop_async(self) -> Future[CommandResult]:
        raise NotImplementedError

    def command(self, command: int, params: tuple[float, ...] = ()) -> CommandResult:
        return self.send_command_async(command, params).result()

    def arm(self, force: bool = False) -> CommandResult:
        return self.arm_async(force).result()

    def disarm(self, force: bool = False) -> CommandResult:
        return self.disarm_async(force).result()

    def set_mode(self, name: str) -> CommandResult:
        return self.set_mode_async(name).result()

    def takeoff(self, alt_m: float) -> CommandResult:
        return self.takeoff_async(alt_m).result()

    def land(self) -> CommandResult:
        return self.land_async().result()

    def offboard_start(self) -> CommandResult:
        return self.offboard_start_async().result()

    def offboard_stop(self) -> CommandResult:
        return self.offboard_stop_async().result()


def check_vector(name: str, value: object) -> np.ndarray:
    """``value`` as a finite float (3,) array, or ValueError naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}; nothing was sent")
    return arr


def accel_allowed(dialect: str, vehicle: str) -> bool:
    """Acceleration feed-forward is sent except to ArduPilot rovers (PROTOCOL.md)."""
    return not (dialect == "ardupilot" and vehicle == "rover")


def dialect_of(autopilot: int) -> Dialect:
    from apf_mav.io.modes import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4

    if autopilot == MAV_AUTOPILOT_PX4:
        return "px4"
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return "unknown"


# MAV_TYPE groups: quad, coaxial, heli, hexa, octo, tri, dodeca, decarotor -> multicopter;
# ground rover, surface boat -> rover.
_MULTICOPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15, 29, 35})
_ROVER_TYPES = frozenset({10, 11})


def vehicle_of(mav_type: int) -> VehicleKind:
    if mav_type in _MULTICOPTER_TYPES:
        return "multicopter"
    if mav_type in _ROVER_TYPES:
        return "rover"
    return "other"


def resolved_future(result: CommandResult) -> Future[CommandResult]:
    fut: Future[CommandResult] = Future()
    fut.set_result(result)
    return fut


def connect_link(settings: LinkSettings) -> VehicleLink:
    """Open the link ``settings`` describe (backend chosen there).

    Returns at once; use :meth:`VehicleLink.wait_autopilot` to wait for the autopilot.

    Raises
    ------
    LinkError
        If the transport cannot be opened (port in use, device missing, TCP refused), or
        the signing key cannot be loaded; the message says what to fix.
    """
    if settings.backend == "mavsdk":
        from apf_mav.io.mavlink_mavsdk import MavsdkLink

        return MavsdkLink(settings)
    from apf_mav.io.mavlink_pymavlink import PymavlinkLink

    return PymavlinkLink(settings)
