"""What the link knows of the pinned autopilot, checked where it enters.

Both backends feed an :class:`AutopilotView` from their receive path (pymavlink's
receive thread, MAVSDK's callbacks) and read :class:`Telemetry` from it. Every value the
companion uses is checked here, once: a NaN, an infinity or a physically absurd number
in LOCAL_POSITION_NED, EXTENDED_SYS_STATE, HOME_POSITION, GPS_GLOBAL_ORIGIN or ATTITUDE is
dropped and counted
(``telemetry_invalid``) and never reaches :class:`Telemetry`; a position sample older
than ``telemetry_max_age_s`` on arrival, by the autopilot's own clock
(:mod:`apf_mav.io.mavlink.clock`), is dropped and counted (``telemetry_stale``).

Ranges (physical bounds for any multicopter or rover this companion flies):
``|x|, |y|, |z| <= 100 km`` in the local frame, ``|vx|, |vy|, |vz| <= 150 m/s``, home
and origin altitude ``-1 km .. 20 km`` AMSL, latitude within 90 and longitude within 180
degrees, home's local position within the local bounds, yaw within 2 pi, ``landed_state``
one of MAV_LANDED_STATE.

The local frame's geodetic origin (:attr:`Telemetry.origin`) is GPS_GLOBAL_ORIGIN's when the
autopilot sent one (PX4 and ArduPilot both do, when it is set or changes, and on request);
until then the one HOME_POSITION implies (home moved back by its x, y, z), with
``use_home_origin``; ``origin_requested`` tells the backend whether to ask for them.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apf_mav.estimation.geodetic import GeoOrigin, origin_from_home
from apf_mav.io.mavlink.clock import AutopilotClock, ClockVerdict
from apf_mav.io.mavlink.protocol import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    Dialect,
    VehicleKind,
    dialect_of,
    landed_of,
    mode_name,
    vehicle_of,
)
from apf_mav.io.mavlink.settings import LinkSettings
from apf_mav.io.mavlink.types import LinkStats, Telemetry, origin_fields

MAX_ABS_POSITION_M = 100_000.0
MAX_ABS_VELOCITY_M_S = 150.0
HOME_ALT_RANGE_M = (-1_000.0, 20_000.0)
UINT32_MAX = 0xFFFFFFFF


def finite_within(values: Sequence[object], limit: float) -> tuple[float, ...] | None:
    """``values`` as floats if every one is a real number with ``|v| <= limit``."""
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float):
            return None
        f = float(v)
        if not (math.isfinite(f) and abs(f) <= limit):
            return None
        out.append(f)
    return tuple(out)


def _lat_lon(lat_e7: object, lon_e7: object) -> tuple[float, float] | None:
    """(lat_deg, lon_deg) from degE7 integers, None if not a WGS84 position."""
    lat = int_within(lat_e7, -900_000_000, 900_000_000)
    lon = int_within(lon_e7, -1_800_000_000, 1_800_000_000)
    return None if lat is None or lon is None else (lat / 1e7, lon / 1e7)


def int_within(value: object, lo: int, hi: int) -> int | None:
    """``value`` as an int in ``lo..hi``, else None (JSON may carry floats or nulls)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, int) and lo <= value <= hi:
        return value
    return None


@dataclass(slots=True)
class _Heard:
    hb_time_s: float | None = None
    custom_mode: int = 0
    base_mode: int = 0
    autopilot: int = 0
    mav_type: int = 0
    pos_time_s: float | None = None  # estimated local time of the sample
    boot_s: float | None = None
    pos: tuple[float, ...] = (0.0, 0.0, 0.0)
    vel: tuple[float, ...] = (0.0, 0.0, 0.0)
    landed: bool | None = None
    home_alt_amsl_m: float | None = None
    home_origin: GeoOrigin | None = None
    gps_origin: GeoOrigin | None = None
    yaw_rad: float | None = None


class AutopilotView:
    """The pinned autopilot's validated state, guarded by one Condition.

    ``stats`` is the backend's counter object; this view increments only the
    ``telemetry_*`` and ``autopilot_reboots`` counters, under its own lock.
    """

    def __init__(self, settings: LinkSettings, stats: LinkStats) -> None:
        self._settings = settings
        self._stats = stats
        self._cond = threading.Condition()
        self._heard = _Heard()
        self._clock = AutopilotClock()

    # ------------------------------------------------------------------ entry points
    def on_heartbeat(self, custom_mode: object, base_mode: object, autopilot: object,
                     mav_type: object, recv_s: float) -> bool:
        """A HEARTBEAT of the pinned autopilot; False (counted) if a field is invalid."""
        cm = int_within(custom_mode, 0, UINT32_MAX)
        bm = int_within(base_mode, 0, 255)
        ap = int_within(autopilot, 0, 255)
        mt = int_within(mav_type, 0, 255)
        with self._cond:
            if cm is None or bm is None or ap is None or mt is None:
                self._stats.telemetry_invalid += 1
                return False
            h = self._heard
            h.hb_time_s, h.custom_mode, h.base_mode, h.autopilot, h.mav_type = \
                recv_s, cm, bm, ap, mt
            self._cond.notify_all()
        return True

    def on_local_position(self, time_boot_ms: object, pos: Sequence[object],
                          vel: Sequence[object], recv_s: float) -> bool:
        """A LOCAL_POSITION_NED; False if invalid, stale or out of order (each counted)."""
        boot = int_within(time_boot_ms, 0, UINT32_MAX)
        p = finite_within(pos, MAX_ABS_POSITION_M) if len(pos) == 3 else None
        v = finite_within(vel, MAX_ABS_VELOCITY_M_S) if len(vel) == 3 else None
        with self._cond:
            if boot is None or p is None or v is None:
                self._stats.telemetry_invalid += 1
                return False
            boot_s = boot / 1000.0
            mapped = self._clock.observe(boot_s, recv_s)
            if mapped.verdict == ClockVerdict.OUT_OF_ORDER:
                self._stats.telemetry_out_of_order += 1
                return False
            if mapped.verdict == ClockVerdict.REBOOT:
                self._stats.autopilot_reboots += 1
            if recv_s - mapped.local_time_s > self._settings.telemetry_max_age_s:
                self._stats.telemetry_stale += 1
                return False
            h = self._heard
            h.pos, h.vel, h.pos_time_s, h.boot_s = p, v, mapped.local_time_s, boot_s
            self._cond.notify_all()
        return True

    def on_landed(self, landed_state: object) -> bool:
        """EXTENDED_SYS_STATE.landed_state; False (counted) if not a MAV_LANDED_STATE."""
        state = int_within(landed_state, 0, 255)
        with self._cond:
            try:
                landed = landed_of(state if state is not None else -1)
            except ValueError:
                self._stats.telemetry_invalid += 1
                return False
            self._heard.landed = landed
        return True

    def on_home(self, alt_amsl_m: object) -> bool:
        """HOME_POSITION altitude (m AMSL); False (counted) if outside the range."""
        lo, hi = HOME_ALT_RANGE_M
        alt = finite_within((alt_amsl_m,), max(abs(lo), abs(hi)))
        with self._cond:
            if alt is None or not lo <= alt[0] <= hi:
                self._stats.telemetry_invalid += 1
                return False
            self._heard.home_alt_amsl_m = alt[0]
        return True

    def on_home_position(self, lat_e7: object, lon_e7: object, alt_mm: object,
                         local_ned_m: Sequence[object] = (0.0, 0.0, 0.0)) -> bool:
        """HOME_POSITION in full (degE7, mm AMSL, its local x, y, z in m); False (counted)
        if a field is invalid. Gives the home altitude and the origin it implies."""
        alt = finite_within((alt_mm,), 1e8)
        geo = _lat_lon(lat_e7, lon_e7)
        local = finite_within(local_ned_m, MAX_ABS_POSITION_M) if len(local_ned_m) == 3 \
            else None
        if alt is None or geo is None or local is None:
            with self._cond:
                self._stats.telemetry_invalid += 1
            return False
        if not self.on_home(alt[0] / 1000.0):
            return False
        origin = origin_from_home(geo[0], geo[1], alt[0] / 1000.0,
                                  (local[0], local[1], local[2]))
        with self._cond:
            self._heard.home_origin = origin
        return True

    def on_global_origin(self, lat_e7: object, lon_e7: object, alt_mm: object) -> bool:
        """GPS_GLOBAL_ORIGIN (degE7, mm AMSL); False (counted) if a field is invalid."""
        lo, hi = HOME_ALT_RANGE_M
        alt = finite_within((alt_mm,), 1e8)
        geo = _lat_lon(lat_e7, lon_e7)
        with self._cond:
            if alt is None or geo is None or not lo <= alt[0] / 1000.0 <= hi:
                self._stats.telemetry_invalid += 1
                return False
            self._heard.gps_origin = GeoOrigin(geo[0], geo[1], alt[0] / 1000.0,
                                               "gps_global_origin")
        return True

    def on_attitude(self, yaw_rad: object) -> bool:
        """ATTITUDE.yaw (rad); False (counted) if not a finite angle within 2 pi."""
        yaw = finite_within((yaw_rad,), 2.0 * math.pi + 1e-6)
        with self._cond:
            if yaw is None:
                self._stats.telemetry_invalid += 1
                return False
            self._heard.yaw_rad = math.remainder(yaw[0], 2.0 * math.pi)
        return True

    def origin_requested(self) -> tuple[bool, bool]:
        """(GPS_GLOBAL_ORIGIN missing, HOME_POSITION missing): what to request."""
        with self._cond:
            return self._heard.gps_origin is None, self._heard.home_origin is None

    def _origin(self) -> GeoOrigin | None:
        h = self._heard
        if h.gps_origin is not None:
            return h.gps_origin
        return h.home_origin if self._settings.use_home_origin else None

    # ------------------------------------------------------------------ readers
    def telemetry(self) -> Telemetry | None:
        now = time.monotonic()
        with self._cond:
            h = self._heard
            if h.hb_time_s is None or h.pos_time_s is None:
                return None
            dialect, vehicle = dialect_of(h.autopilot), vehicle_of(h.mav_type)
            return Telemetry(
                time_s=h.pos_time_s, pos_ned_m=np.array(h.pos, dtype=float),
                vel_ned_m_s=np.array(h.vel, dtype=float),
                armed=bool(h.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
                mode=mode_name(dialect, vehicle, h.custom_mode), custom_mode=h.custom_mode,
                landed=h.landed, dialect=dialect, vehicle=vehicle, mav_type=h.mav_type,
                sysid=self._settings.target_sysid, compid=self._settings.target_compid,
                heartbeat_age_s=now - h.hb_time_s, position_age_s=now - h.pos_time_s,
                home_alt_amsl_m=h.home_alt_amsl_m, autopilot_time_s=h.boot_s,
                yaw_rad=h.yaw_rad, **origin_fields(self._origin()))  # type: ignore[arg-type]

    def wait_autopilot(self, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(
                lambda: self._heard.hb_time_s is not None and self._heard.pos_time_s is not None,
                timeout=timeout_s)

    def autopilot_alive(self, now_s: float | None = None) -> bool:
        now = time.monotonic() if now_s is None else now_s
        with self._cond:
            hb = self._heard.hb_time_s
        return hb is not None and now - hb < self._settings.heartbeat_timeout_s

    def dialect_vehicle(self) -> tuple[Dialect, VehicleKind] | None:
        """(dialect, vehicle) from the autopilot's heartbeat; None before the first."""
        with self._cond:
            if self._heard.hb_time_s is None:
                return None
            return dialect_of(self._heard.autopilot), vehicle_of(self._heard.mav_type)

    def custom_mode(self) -> int | None:
        with self._cond:
            return None if self._heard.hb_time_s is None else self._heard.custom_mode

    def yaw_rad(self) -> float | None:
        """The last ATTITUDE.yaw (rad), None before it is heard."""
        with self._cond:
            return self._heard.yaw_rad

    def home_alt_amsl_m(self) -> float | None:
        with self._cond:
            return self._heard.home_alt_amsl_m
