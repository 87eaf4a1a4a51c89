"""What crosses the link's seam: telemetry, command results, counters, the error."""

from __future__ import annotations

import copy
import dataclasses
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from apf_mav.estimation.geodetic import GeoOrigin
from apf_mav.io.mavlink.protocol import Dialect, MavResult, VehicleKind, result_name


class LinkError(RuntimeError):
    """The link could not be opened or was used after close (message says why)."""


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The pinned autopilot's latest accepted state.

    Every value here passed the entry checks (:mod:`apf_mav.io.mavlink.state`): finite,
    within physical ranges, not older than ``telemetry_max_age_s`` when it arrived.

    Attributes
    ----------
    time_s: local ``time.monotonic()`` at which the autopilot took the position sample,
        estimated from its ``time_boot_ms`` (:class:`apf_mav.io.mavlink.clock.AutopilotClock`;
        the constant part of the transport delay is not included: it cannot be known
        without a time sync, and on a direct link it is well under a millisecond).
    pos_ned_m, vel_ned_m_s: (3,) local NED position (m) and velocity (m/s), from
        LOCAL_POSITION_NED.
    armed: MAV_MODE_FLAG_SAFETY_ARMED of the last heartbeat.
    mode: mode name from :mod:`apf_mav.io.mavlink.protocol` (``UNKNOWN(<n>)`` if not in
        the table).
    custom_mode: HEARTBEAT.custom_mode as sent.
    landed: True on the ground, False in the air, None unknown (EXTENDED_SYS_STATE).
    dialect: ``px4`` | ``ardupilot`` | ``unknown`` (HEARTBEAT.autopilot).
    vehicle: ``multicopter`` | ``rover`` | ``other`` (HEARTBEAT.type); mav_type the raw.
    sysid, compid: the autopilot's ids (always the pinned ones).
    heartbeat_age_s: seconds since the last accepted heartbeat arrived, at the
        ``telemetry()`` call.
    position_age_s: the position sample's age at the ``telemetry()`` call, on the
        autopilot's clock (``now - time_s``): a sample that sat in a buffer is old.
    home_alt_amsl_m: home altitude AMSL (m) from HOME_POSITION, None until heard.
    autopilot_time_s: the sample's ``time_boot_ms`` in seconds (the autopilot's clock).
    origin_lat_deg, origin_lon_deg, origin_alt_amsl_m, origin_source: the local frame's
        geodetic origin (:attr:`origin`): GPS_GLOBAL_ORIGIN when heard, else the one
        HOME_POSITION implies (home moved back by its local x, y, z), else None. Plain
        fields, so every recorder of the snapshot keeps them as numbers.
    yaw_rad: heading from ATTITUDE (rad, from north, clockwise), None until heard.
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
    autopilot_time_s: float | None = None
    origin_lat_deg: float | None = None
    origin_lon_deg: float | None = None
    origin_alt_amsl_m: float | None = None
    origin_source: str | None = None
    yaw_rad: float | None = None

    @property
    def origin(self) -> GeoOrigin | None:
        """The local frame's geodetic origin, or None before one is known."""
        if (self.origin_lat_deg is None or self.origin_lon_deg is None
                or self.origin_alt_amsl_m is None):
            return None
        source = self.origin_source if self.origin_source in (
            "gps_global_origin", "home_position", "configured") else "gps_global_origin"
        return GeoOrigin(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_amsl_m,
                         source)  # type: ignore[arg-type]


def origin_fields(origin: GeoOrigin | None) -> dict[str, object]:
    """The :class:`Telemetry` fields of ``origin`` (all None without one)."""
    if origin is None:
        return {}
    return {"origin_lat_deg": origin.lat_deg, "origin_lon_deg": origin.lon_deg,
            "origin_alt_amsl_m": origin.alt_amsl_m, "origin_source": origin.source}


@dataclass(frozen=True, slots=True)
class YawTarget:
    """The heading part of a setpoint: ``yaw_rad`` a heading to turn to (rad from north,
    clockwise), or ``yaw_rate_rad_s`` a turn rate; exactly one is set, finite."""

    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    def __post_init__(self) -> None:
        given = [v for v in (self.yaw_rad, self.yaw_rate_rad_s) if v is not None]
        if len(given) != 1 or not all(np.isfinite(v) for v in given):
            raise ValueError(f"a yaw target is one finite yaw or yaw rate, got {self!r}")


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
        return self.result == MavResult.ACCEPTED

    @property
    def timed_out(self) -> bool:
        return self.result is None

    @property
    def result_name(self) -> str:
        return result_name(self.result)


def resolved_future(result: CommandResult) -> Future[CommandResult]:
    """A Future already holding ``result``."""
    fut: Future[CommandResult] = Future()
    fut.set_result(result)
    return fut


@dataclass(slots=True)
class LinkStats:
    """Counters since the link opened. ``VehicleLink.stats`` returns a snapshot copy.

    Sending: ``sent`` packets, of which ``setpoints_sent``, ``heartbeats_sent``,
    ``commands_sent`` (attempts); ``command_timeouts`` (no final ACK); ``unsent_no_peer``
    (udpin: dropped before the autopilot's address was known); ``send_errors``
    (the transport refused or would block).
    Receiving: ``received`` messages decoded; ``foreign`` from another sysid/compid;
    ``foreign_address`` datagrams from an address that is not the autopilot's (never
    parsed); ``repins`` (the autopilot reappeared at a new address after it fell
    silent); ``bad_data`` (CRC, framing); ``parse_errors`` (the parser raised).
    Signing: ``signed_ok``, ``signed_bad``, ``unsigned_rejected``, ``unsigned_accepted``.
    Telemetry entry checks: ``telemetry_invalid`` (non-finite or out-of-range value),
    ``telemetry_stale`` (older than ``telemetry_max_age_s`` on arrival),
    ``telemetry_out_of_order`` (not newer than the last sample), ``autopilot_reboots``
    (its clock restarted). MAVSDK backend: ``watchdog_trips``.
    """

    sent: int = 0
    received: int = 0
    setpoints_sent: int = 0
    heartbeats_sent: int = 0
    commands_sent: int = 0
    command_timeouts: int = 0
    unsent_no_peer: int = 0
    send_errors: int = 0
    foreign: int = 0
    foreign_address: int = 0
    repins: int = 0
    bad_data: int = 0
    parse_errors: int = 0
    signed_ok: int = 0
    signed_bad: int = 0
    unsigned_rejected: int = 0
    unsigned_accepted: int = 0
    telemetry_invalid: int = 0
    telemetry_stale: int = 0
    telemetry_out_of_order: int = 0
    autopilot_reboots: int = 0
    watchdog_trips: int = 0

    def snapshot(self) -> LinkStats:
        return copy.copy(self)

    def as_dict(self) -> dict[str, int]:
        """Every counter by name (for status messages and logs)."""
        return dataclasses.asdict(self)


def check_vector(name: str, value: object) -> np.ndarray:
    """``value`` as a finite float (3,) array, or ValueError naming ``name`` (setpoints
    are checked with this before anything is sent)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}; nothing was sent")
    return arr
