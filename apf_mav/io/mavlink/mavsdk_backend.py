"""The MAVSDK backend of :class:`~apf_mav.io.mavlink.interfaces.VehicleLink` (mavsdk 4.x).

Uses the native ctypes binding (``mavsdk.Mavsdk``, plugins Telemetry, Action, Offboard,
MavlinkDirect), not the old gRPC API.

- Identity: ``Configuration.create_manual(own_sysid, own_compid (195), True)``; MAVSDK
  sends its own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) from its own thread, so
  :meth:`MavsdkLink.send_heartbeat` cannot put the loop's health on the wire: it only
  records it (documented limitation; use the pymavlink backend where that matters).
- The autopilot is pinned: the system with ``target_sysid`` that has an autopilot
  component. HEARTBEAT and LOCAL_POSITION_NED come through MavlinkDirect, filtered on
  (target_sysid, target_compid), and enter the same checks as the pymavlink backend's
  (:class:`~apf_mav.io.mavlink.state.AutopilotView`: finite, in range, aged by the
  autopilot's ``time_boot_ms``); MAVSDK writes a NaN as JSON null, which is refused.
  Landed state from the Telemetry plugin; HOME_POSITION, GPS_GLOBAL_ORIGIN (requested
  with MAV_CMD_REQUEST_MESSAGE until heard) and ATTITUDE through MavlinkDirect, into the
  same checks.
- Setpoints: ``Offboard.set_velocity_ned`` (MAVSDK sends type_mask 2503: velocity + yaw;
  the yaw sent is the setpoint's yaw target when given, else the vehicle's yaw when the
  stream began, so it does not turn). MAVSDK's velocity setpoint has no yaw *rate*: a
  rate target is sent as the heading it reaches in one 0.05 s re-send period.
  MAVSDK offboard has no velocity + acceleration setpoint without a position target, so
  ``acc_ned_m_s2`` is checked but not sent.
- MAVSDK re-sends the last setpoint at 20 Hz by itself from the first ``set_*`` call on.
  A stalled planner would keep the vehicle flying its last velocity, so this backend has
  its own **watchdog**: when ``send_velocity`` has not been called for
  ``setpoint_watchdog_s`` it sets zero velocity (a brake), and after another
  ``setpoint_watchdog_s`` it hands over to the hold mode if the vehicle is still in the
  offboard mode (``Offboard.stop()``), or else only stops MAVSDK's re-sending (it never
  takes the mode from a pilot who took it).
- :meth:`MavsdkLink.stop_setpoints` stops MAVSDK's re-sending without a mode change (the
  Offboard plugin is destroyed and a fresh one made).
- Commands run on a 2-thread pool (:mod:`~apf_mav.io.mavlink.mavsdk_commands`;
  MAVSDK's blocking calls: 0.5 s timeout, 3 retries).
- Transport: MAVSDK's own. On ``udpin`` it answers every address that spoke valid
  MAVLink to it (docs/companion.md says what to configure); signing is not available.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np
from mavsdk import Configuration, Mavsdk, MavsdkError
from mavsdk.plugins.action import Action
from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry as MsTelemetry

from apf_mav.io.mavlink import protocol as p
from apf_mav.io.mavlink.interfaces import VehicleLink
from apf_mav.io.mavlink.mavsdk_commands import (
    CommandPool,
    Outcome,
    call,
    command_long,
    direct_command,
    route_mavsdk_logs,
)
from apf_mav.io.mavlink.mavsdk_feed import DirectFeed
from apf_mav.io.mavlink.settings import LinkSettings
from apf_mav.io.mavlink.state import AutopilotView
from apf_mav.io.mavlink.types import (
    CommandResult,
    LinkError,
    LinkStats,
    Telemetry,
    YawTarget,
    check_vector,
    resolved_future,
)

log = logging.getLogger(__name__)
WATCH_S = 0.02  # watchdog/attach thread period

@dataclass(slots=True)
class _Plugins:
    telemetry: MsTelemetry
    action: Action
    direct: MavlinkDirect
    offboard: Offboard


class MavsdkLink(VehicleLink):
    """VehicleLink over MAVSDK 4 (see the module docstring)."""

    def __init__(self, settings: LinkSettings) -> None:
        if settings.signing_configured:
            raise LinkError("MAVSDK has no message signing: use backend 'pymavlink'")
        route_mavsdk_logs()
        self.settings = settings
        self._cfg = Configuration.create_manual(settings.own_sysid,
                                                settings.resolved_own_compid, True)
        self._mavsdk = Mavsdk(self._cfg)
        url = settings.connection.mavsdk_url()
        result = self._mavsdk.add_any_connection(url)
        if int(result) != 0:
            self._mavsdk.destroy()
            self._cfg.destroy()
            raise LinkError(f"MAVSDK cannot open {url}: {result.name}")
        self._lock = threading.Lock()
        self._stats = LinkStats()
        self._view = AutopilotView(settings, self._stats)
        self._feed = DirectFeed(settings, self._view, self._stats, self._lock)
        self._plugins: _Plugins | None = None
        self._system: Any = None
        self._last_sp_s: float | None = None  # None: MAVSDK is not re-sending anything
        self._braked = False
        self._stream_yaw_deg: float | None = None
        self._origin_asked_s = -math.inf
        self._commands = CommandPool(self._stats, self._lock)
        self._closed = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavsdk-watch", daemon=True)
        self._thread.start()
        log.info("MAVSDK link on %s as %d/%d, autopilot pinned to %d/%d", url,
                 settings.own_sysid, settings.resolved_own_compid, settings.target_sysid,
                 settings.target_compid)

    # ---------------------------------------------------------------- telemetry
    def telemetry(self) -> Telemetry | None:
        return self._view.telemetry()

    def autopilot_alive(self) -> bool:
        return self._view.autopilot_alive()

    def wait_autopilot(self, timeout_s: float) -> bool:
        return self._view.wait_autopilot(timeout_s)

    # ---------------------------------------------------------------- attach + watchdog
    def _run(self) -> None:
        while not self._stop.wait(WATCH_S):
            try:
                if self._plugins is None:
                    self._try_attach()
                else:
                    self._watchdog(time.monotonic())
                    self._request_origin(time.monotonic())
            except MavsdkError:  # a MAVSDK error must not kill the watchdog
                log.exception("MAVSDK link thread")

    def _try_attach(self) -> None:
        chosen = None
        for system in self._mavsdk.get_systems():
            if (chosen is None and system.get_system_id() == self.settings.target_sysid
                    and system.has_autopilot()):
                chosen = system
            else:
                system.destroy()
        if chosen is None:
            return
        plugins = _Plugins(MsTelemetry(chosen), Action(chosen), MavlinkDirect(chosen),
                           Offboard(chosen))
        self._feed.subscribe(plugins.direct)
        plugins.telemetry.subscribe_landed_state(self._feed.on_landed)
        with self._lock:
            self._system, self._plugins = chosen, plugins
        log.info("MAVSDK: autopilot %d attached", self.settings.target_sysid)

    def _offboard(self) -> Offboard:
        with self._lock:
            if self._plugins is None:
                raise LinkError("MAVSDK has not found the autopilot yet")
            return self._plugins.offboard

    def _watchdog(self, now: float) -> None:
        with self._lock:
            last, braked = self._last_sp_s, self._braked
        if last is None:
            return
        wd = self.settings.setpoint_watchdog_s
        if not braked and now - last > wd:
            log.warning("no setpoint for %.2f s: watchdog sets zero velocity", now - last)
            with self._lock:
                self._braked = True
                self._stats.watchdog_trips += 1
            self._set_velocity(np.zeros(3))
        elif braked and now - last > 2 * wd:
            offboard = self._offboard()
            if offboard.is_active() and self._in_offboard_mode():
                log.warning("still no setpoint: watchdog hands over to hold (offboard stop)")
                call(offboard.stop)
            self.stop_setpoints()  # never a mode change when someone else has the mode

    def _in_offboard_mode(self) -> bool:
        """Is the vehicle (last heartbeat) in OFFBOARD (PX4) / GUIDED (ArduPilot)?"""
        dv, custom = self._view.dialect_vehicle(), self._view.custom_mode()
        if dv is None or dv[0] == "unknown":
            return False
        table = p.mode_table(dv[0], p.table_kind(dv[1]))
        return custom == table[p.OFFBOARD_MODE[dv[0]]]

    # ---------------------------------------------------------------- callbacks (MAVSDK)
    def _vehicle_yaw_deg(self) -> float:
        """The vehicle's heading (ATTITUDE), degrees; NaN before it is heard."""
        yaw = self._view.yaw_rad()
        return math.nan if yaw is None else math.degrees(yaw)

    def _request_origin(self, now: float) -> None:
        """MAV_CMD_REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN / HOME_POSITION while not heard,
        every ``origin_request_s`` (fire and forget)."""
        every = self.settings.origin_request_s
        if every <= 0.0 or now - self._origin_asked_s < every:
            return
        self._origin_asked_s = now
        with self._lock:
            plugins = self._plugins
        if plugins is None:
            return
        gps_missing, home_missing = self._view.origin_requested()
        for missing, msg_id in ((gps_missing, p.MSG_ID_GPS_GLOBAL_ORIGIN),
                                (home_missing, p.MSG_ID_HOME_POSITION)):
            if missing:
                plugins.direct.send_message(command_long(
                    self.settings, p.MavCmd.REQUEST_MESSAGE, (float(msg_id),)))

    # ---------------------------------------------------------------- setpoints
    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      yaw: YawTarget | None = None) -> None:
        """``Offboard.set_velocity_ned``; acceleration is checked but not sent, a yaw
        target becomes the setpoint's yaw (see the module docstring). Feeds the watchdog.
        ValueError on non-finite input; dropped (nothing to send to) before the autopilot
        is found."""
        vel = check_vector("vel_ned_m_s", vel_ned_m_s)
        if acc_ned_m_s2 is not None:
            check_vector("acc_ned_m_s2", acc_ned_m_s2)
        if self._closed:
            raise LinkError("the MAVLink link is closed")
        dv = self._view.dialect_vehicle()
        yaw_deg = None
        if yaw is not None and (dv is None or p.yaw_honoured(*dv)):
            yaw_deg = math.degrees(yaw.yaw_rad) if yaw.yaw_rad is not None else \
                self._vehicle_yaw_deg() + math.degrees(float(yaw.yaw_rate_rad_s or 0.0)) \
                * WATCH_S * 2.5
        with self._lock:
            if self._plugins is None:
                self._stats.unsent_no_peer += 1
                return
            self._last_sp_s = time.monotonic()
            self._braked = False
            if yaw_deg is not None and math.isfinite(yaw_deg):
                self._stream_yaw_deg = yaw_deg
        self._set_velocity(vel)
        with self._lock:
            self._stats.setpoints_sent += 1

    def _set_velocity(self, vel: np.ndarray) -> None:
        with self._lock:
            if self._stream_yaw_deg is None:
                yaw = self._vehicle_yaw_deg()
                self._stream_yaw_deg = yaw if math.isfinite(yaw) else 0.0
            yaw_deg = self._stream_yaw_deg
        setpoint = VelocityNedYaw(float(vel[0]), float(vel[1]), float(vel[2]), yaw_deg)
        for _ in range(2):  # the plugin may be replaced by stop_setpoints() meanwhile
            offboard = self._offboard()
            try:
                offboard.set_velocity_ned(setpoint)
                return
            except RuntimeError:  # destroyed under us: take the fresh one
                continue
            except MavsdkError as e:
                raise LinkError(f"MAVSDK refused the setpoint: {e}") from e
        raise LinkError("MAVSDK offboard plugin unavailable")

    def stop_setpoints(self) -> None:
        """Stop MAVSDK re-sending the last setpoint, without any mode change: the Offboard
        plugin is replaced by a fresh one. The next ``send_velocity`` starts again."""
        with self._lock:
            if self._plugins is None:
                return
            old = self._plugins.offboard
            self._plugins.offboard = Offboard(self._system)
            self._last_sp_s = None
            self._braked = False
            self._stream_yaw_deg = None
        old.destroy()

    def send_heartbeat(self, state_ok: bool) -> None:
        """Recorded only: MAVSDK sends the companion's HEARTBEAT itself (module docstring)."""
        with self._lock:
            self._stats.heartbeats_sent += 1
        if not state_ok:
            log.debug("loop reports not OK (MAVSDK heartbeats cannot carry it)")

    # ---------------------------------------------------------------- commands
    def _submit(self, command: int, fn: Callable[[_Plugins], Outcome],
                ) -> Future[CommandResult]:
        with self._lock:
            plugins = self._plugins
        if self._closed or plugins is None:
            why = "link closed" if self._closed else "autopilot not found yet"
            return resolved_future(CommandResult(command, None, 0, 0.0, why))
        return self._commands.submit(command, lambda: fn(plugins))

    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        if len(params) > 7 or not all(isinstance(x, int | float) for x in params):
            raise ValueError(f"COMMAND_LONG takes up to 7 numeric params, got {params!r}")
        fp = tuple(float(x) for x in params)
        return self._submit(command, lambda pl: direct_command(pl.direct, self.settings,
                                                                command, fp))

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        """A plain DO_SET_MODE through MavlinkDirect (ValueError for a mode the dialect has
        not). To fly offboard use :meth:`offboard_start_async` (MAVSDK's Offboard.start(),
        which also arms MAVSDK's own mode watch)."""
        dv = self._view.dialect_vehicle()
        if dv is None or dv[0] == "unknown":
            return resolved_future(CommandResult(p.MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                                 "autopilot dialect not known yet"))
        return self.send_command_async(p.MAV_CMD_DO_SET_MODE, p.mode_params(*dv, name))

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        if force:
            return self.send_command_async(p.MAV_CMD_COMPONENT_ARM_DISARM,
                                           (1.0, p.ARM_FORCE_MAGIC))
        return self._submit(p.MAV_CMD_COMPONENT_ARM_DISARM,
                            lambda pl: call(pl.action.arm))

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        if force:
            return self.send_command_async(p.MAV_CMD_COMPONENT_ARM_DISARM,
                                           (0.0, p.ARM_FORCE_MAGIC))
        return self._submit(p.MAV_CMD_COMPONENT_ARM_DISARM,
                            lambda pl: call(pl.action.disarm))

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        """MAV_CMD_NAV_TAKEOFF through MavlinkDirect with the protocol's params (PX4: AMSL
        from the home altitude); Action.takeoff would need the PX4 parameter
        MIS_TAKEOFF_ALT, which not every autopilot has."""
        dv = self._view.dialect_vehicle()
        params = p.takeoff_params(dv[0] if dv else None, alt_m, self._view.home_alt_amsl_m())
        return self.send_command_async(p.MAV_CMD_NAV_TAKEOFF, params)

    def land_async(self) -> Future[CommandResult]:
        dv = self._view.dialect_vehicle()
        if dv is not None and dv[1] == "rover":
            return self.set_mode_async(p.HOLD_MODE[(dv[0], "rover")] if dv[0] != "unknown"
                                       else "HOLD")
        return self._submit(p.MAV_CMD_NAV_LAND, lambda pl: call(pl.action.land))

    def offboard_start_async(self) -> Future[CommandResult]:
        """Offboard.start(): needs a send_velocity first (else DENIED, NO_SETPOINT_SET)."""
        return self._submit(p.MAV_CMD_DO_SET_MODE,
                            lambda pl: call(self._offboard().start))

    def offboard_stop_async(self) -> Future[CommandResult]:
        """Offboard.stop(): MAVSDK stops re-sending and switches to its hold mode."""
        def run(pl: _Plugins) -> Outcome:
            res = call(self._offboard().stop)
            self.stop_setpoints()
            return res

        return self._submit(p.MAV_CMD_DO_SET_MODE, run)

    # ---------------------------------------------------------------- state
    @property
    def stats(self) -> LinkStats:
        with self._lock:
            return self._stats.snapshot()

    def close(self) -> None:
        """Stop the watchdog, wait for commands in flight (bounded by MAVSDK's own
        timeouts), resolve the rest as "link closed", then destroy MAVSDK."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._commands.close()
        self._mavsdk.destroy()
        self._cfg.destroy()
