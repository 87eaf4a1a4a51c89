"""The MAVSDK backend of :class:`apf_mav.io.mavlink_link.VehicleLink` (mavsdk 4.x wheel).

Uses the native ctypes binding (``mavsdk.Mavsdk``, plugins Telemetry, Action, Offboard,
MavlinkDirect), not the old gRPC API.

- Identity: ``Configuration.create_manual(own_sysid, own_compid (195), True)``; MAVSDK
  sends its own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) from its own thread, so
  :meth:`MavsdkLink.send_heartbeat` cannot put the loop's health on the wire: it only
  records it (documented limitation; use the pymavlink backend where that matters).
- The autopilot is pinned: the system with ``target_sysid`` that has an autopilot
  component; HEARTBEAT fields (custom_mode, autopilot, type) come through MavlinkDirect,
  filtered on (target_sysid, target_compid); position/velocity from
  ``position_velocity_ned``; landed state from ``landed_state``.
- Setpoints: ``Offboard.set_velocity_ned`` (MAVSDK sends type_mask 2503: velocity + yaw;
  the yaw sent is the vehicle's yaw when the stream began, so it does not turn).
  MAVSDK offboard has no velocity + acceleration setpoint without a position target, so
  ``acc_ned_m_s2`` is ignored by this backend.
- MAVSDK re-sends the last setpoint at 20 Hz by itself from the first ``set_*`` call on
  (before ``start()`` too). A stalled planner would keep the vehicle flying its last
  velocity, so this backend has its own **watchdog**: when ``send_velocity`` has not
  been called for ``setpoint_watchdog_s`` it sets zero velocity (a brake), and after
  another ``setpoint_watchdog_s`` without a setpoint it hands over to the hold mode if
  the vehicle is still in the offboard mode (``Offboard.stop()``), or else only stops
  MAVSDK's re-sending (it never takes the mode from a pilot who took it).
- :meth:`MavsdkLink.stop_setpoints` stops MAVSDK's re-sending without a mode change (the
  Offboard plugin is destroyed and a fresh one made): the daemon calls it when someone
  else changed the mode, since ``Offboard.stop()`` would take the mode back to hold.
- Commands run on a small worker pool (MAVSDK's blocking calls: 0.5 s timeout, 3
  retries); ``*_async`` return futures resolving to a CommandResult, never raising.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from apf_mav.io import modes
from apf_mav.io.mavlink_link import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    AutopilotStateView,
    BlockingCommands,
    CommandResult,
    LinkError,
    LinkSettings,
    LinkState,
    LinkStats,
    check_vector,
    dialect_of,
    resolved_future,
    vehicle_of,
)
from apf_mav.io.mavlink_pymavlink import mode_params, takeoff_params

log = logging.getLogger(__name__)
_mavsdk_log = logging.getLogger("mavsdk")
WATCH_S = 0.02  # watchdog/attach thread period
_log_routed = False
_log_lock = threading.Lock()

# MAVSDK result names -> MAV_RESULT (None: no final ACK)
_RESULT_BY_NAME: dict[str, int | None] = {
    "SUCCESS": MAV_RESULT_ACCEPTED, "BUSY": MAV_RESULT_TEMPORARILY_REJECTED,
    "COMMAND_DENIED": MAV_RESULT_DENIED, "COMMAND_DENIED_LANDED_STATE_UNKNOWN":
    MAV_RESULT_DENIED, "COMMAND_DENIED_NOT_LANDED": MAV_RESULT_DENIED,
    "UNSUPPORTED": MAV_RESULT_UNSUPPORTED, "NO_SETPOINT_SET": MAV_RESULT_DENIED,
    "FAILED": MAV_RESULT_FAILED, "TIMEOUT": None, "NO_SYSTEM": None,
    "CONNECTION_ERROR": None,
}


def _route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (logger ``mavsdk``), once."""
    global _log_routed
    from mavsdk import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}
    with _log_lock:
        if _log_routed:
            return

        def on_log(level: Any, message: str, file: str | None, line: int) -> bool:
            _mavsdk_log.log(levels.get(level, logging.INFO), "%s (%s:%d)", message, file, line)
            return True

        log_subscribe(on_log)
        _log_routed = True


@dataclass(slots=True)
class _State(LinkState):
    yaw_deg: float = math.nan


class MavsdkLink(AutopilotStateView, BlockingCommands):
    """VehicleLink over MAVSDK 4 (see the module docstring)."""

    _state: _State  # LinkState plus the yaw MAVSDK's offboard setpoints need

    def __init__(self, settings: LinkSettings) -> None:
        if settings.signing_configured:
            raise LinkError("MAVSDK has no message signing: use backend 'pymavlink'")
        from mavsdk import Configuration, Mavsdk

        _route_mavsdk_logs()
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
        self._lock = threading.Condition()
        self._state_cond = self._lock  # AutopilotStateView reads the state under it
        self._state = _State()
        self._plugins: dict[str, Any] = {}
        self._system: Any = None
        self._counts = dict.fromkeys(("setpoints_sent", "heartbeats_sent", "commands_sent",
                                      "command_timeouts", "received", "watchdog_trips"), 0)
        self._last_sp_s: float | None = None  # None: MAVSDK is not re-sending anything
        self._braked = False
        self._stream_yaw_deg: float | None = None
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="mavsdk-cmd")
        self._outstanding: dict[Future[CommandResult], int] = {}
        self._closed = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavsdk-watch", daemon=True)
        self._thread.start()
        log.info("MAVSDK link on %s as %d/%d, autopilot pinned to %d/%d", url,
                 settings.own_sysid, settings.resolved_own_compid, settings.target_sysid,
                 settings.target_compid)

    # ---------------------------------------------------------------- attach + watchdog
    def _run(self) -> None:
        while not self._stop.wait(WATCH_S):
            try:
                if self._system is None:
                    self._try_attach()
                else:
                    self._watchdog(time.monotonic())
            except Exception:  # a MAVSDK error must not kill the watchdog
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
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry as MsTelemetry

        tel, direct = MsTelemetry(chosen), MavlinkDirect(chosen)
        self._plugins = {"telemetry": tel, "action": Action(chosen), "direct": direct,
                         "offboard": self._new_offboard(chosen)}
        direct.subscribe_message("HEARTBEAT", self._on_heartbeat)
        tel.subscribe_position_velocity_ned(self._on_position)
        tel.subscribe_landed_state(self._on_landed)
        tel.subscribe_attitude_euler(self._on_attitude)
        tel.subscribe_home(self._on_home)
        with self._lock:
            self._system = chosen
        log.info("MAVSDK: autopilot %d attached", self.settings.target_sysid)

    @staticmethod
    def _new_offboard(system: Any) -> Any:
        from mavsdk.plugins.offboard import Offboard

        return Offboard(system)

    def _watchdog(self, now: float) -> None:
        with self._lock:
            last = self._last_sp_s
            braked = self._braked
        if last is None:
            return
        wd = self.settings.setpoint_watchdog_s
        if not braked and now - last > wd:
            log.warning("no setpoint for %.2f s: watchdog sets zero velocity", now - last)
            with self._lock:
                self._braked = True
                self._counts["watchdog_trips"] += 1
            self._set_velocity(np.zeros(3))
        elif braked and now - last > 2 * wd:
            offboard = self._plugins["offboard"]
            if offboard.is_active() and self._in_offboard_mode():
                log.warning("still no setpoint: watchdog hands over to hold (offboard stop)")
                self._call(offboard.stop)
            self.stop_setpoints()  # never a mode change when someone else has the mode

    def _in_offboard_mode(self) -> bool:
        """Is the vehicle (last heartbeat) in OFFBOARD (PX4) / GUIDED (ArduPilot)?"""
        with self._lock:
            s = self._state
            dialect, vehicle = dialect_of(s.autopilot), vehicle_of(s.mav_type)
            custom = s.custom_mode
        if dialect == "unknown":
            return False
        kind = "rover" if vehicle == "rover" else "multicopter"
        return custom == modes.mode_table(dialect, kind)[modes.OFFBOARD_MODE[dialect]]

    # ---------------------------------------------------------------- callbacks (MAVSDK)
    def _on_heartbeat(self, msg: Any, _ud: Any) -> None:
        if (msg.system_id, msg.component_id) != (self.settings.target_sysid,
                                                 self.settings.target_compid):
            return
        f = json.loads(msg.fields_json)
        with self._lock:
            s = self._state
            s.hb_time_s = time.monotonic()
            s.custom_mode = int(f["custom_mode"])
            s.base_mode = int(f["base_mode"])
            s.autopilot = int(f["autopilot"])
            s.mav_type = int(f["type"])
            self._counts["received"] += 1
            self._lock.notify_all()

    def _on_position(self, pv: Any, _ud: Any) -> None:
        p, v = pv.position, pv.velocity
        with self._lock:
            self._state.pos = (p.north_m, p.east_m, p.down_m)
            self._state.vel = (v.north_m_s, v.east_m_s, v.down_m_s)
            self._state.pos_time_s = time.monotonic()
            self._counts["received"] += 1
            self._lock.notify_all()

    def _on_landed(self, landed: Any, _ud: Any) -> None:
        with self._lock:
            self._state.landed = {1: True, 2: False, 3: False, 4: False}.get(int(landed))

    def _on_home(self, home: Any, _ud: Any) -> None:
        alt = float(home.absolute_altitude_m)
        if math.isfinite(alt):
            with self._lock:
                self._state.home_alt_amsl_m = alt

    def _on_attitude(self, euler: Any, _ud: Any) -> None:
        with self._lock:
            self._state.yaw_deg = float(euler.yaw_deg)

    # ---------------------------------------------------------------- setpoints
    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      ) -> None:
        """``Offboard.set_velocity_ned``; acceleration is checked but not sent (see the
        module docstring). Feeds the watchdog. ValueError on non-finite input; dropped
        (nothing to send to) before the autopilot is found."""
        vel = check_vector("vel_ned_m_s", vel_ned_m_s)
        if acc_ned_m_s2 is not None:
            check_vector("acc_ned_m_s2", acc_ned_m_s2)
        if self._closed:
            raise LinkError("the MAVLink link is closed")
        if self._system is None:
            log.debug("setpoint dropped: MAVSDK has not found the autopilot yet")
            return
        with self._lock:
            self._last_sp_s = time.monotonic()
            self._braked = False
        self._set_velocity(vel)
        self._counts["setpoints_sent"] += 1

    def _set_velocity(self, vel: np.ndarray) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        with self._lock:
            if self._stream_yaw_deg is None:
                yaw = self._state.yaw_deg
                self._stream_yaw_deg = yaw if math.isfinite(yaw) else 0.0
            yaw_deg = self._stream_yaw_deg
        setpoint = VelocityNedYaw(float(vel[0]), float(vel[1]), float(vel[2]), yaw_deg)
        from mavsdk import MavsdkError

        for _ in range(2):  # the plugin may be replaced by stop_setpoints() meanwhile
            with self._lock:
                offboard = self._plugins["offboard"]
            try:
                offboard.set_velocity_ned(setpoint)
                return
            except RuntimeError:
                continue
            except MavsdkError as e:
                raise LinkError(f"MAVSDK refused the setpoint: {e}") from e
        raise LinkError("MAVSDK offboard plugin unavailable")

    def stop_setpoints(self) -> None:
        """Stop MAVSDK re-sending the last setpoint, without any mode change: the Offboard
        plugin is replaced by a fresh one. The next ``send_velocity`` starts again."""
        with self._lock:
            if self._system is None:
                return
            old = self._plugins["offboard"]
            self._plugins["offboard"] = self._new_offboard(self._system)
            self._last_sp_s = None
            self._braked = False
            self._stream_yaw_deg = None
        old.destroy()

    def send_heartbeat(self, state_ok: bool) -> None:
        """Recorded only: MAVSDK sends the companion's HEARTBEAT itself (module docstring)."""
        self._counts["heartbeats_sent"] += 1
        if not state_ok:
            log.debug("loop reports not OK (MAVSDK heartbeats cannot carry it)")

    # ---------------------------------------------------------------- commands
    def _submit(self, command: int, fn: Callable[[], tuple[int | None, str]],
                ) -> Future[CommandResult]:
        if self._closed or self._system is None:
            why = "link closed" if self._closed else "autopilot not found yet"
            return resolved_future(CommandResult(command, None, 0, 0.0, why))
        fut: Future[CommandResult] = Future()
        started = time.monotonic()
        self._counts["commands_sent"] += 1

        def task() -> None:
            try:
                result, detail = fn()
            except Exception as e:  # any MAVSDK failure becomes a result, never a raise
                result, detail = None, f"{type(e).__name__}: {e}"
            if result is None:
                self._counts["command_timeouts"] += 1
            if not fut.done():
                fut.set_result(CommandResult(command, result, 1, time.monotonic() - started,
                                             detail))
            self._outstanding.pop(fut, None)

        self._outstanding[fut] = command
        self._pool.submit(task)
        return fut

    @staticmethod
    def _call(method: Callable[..., Any], *args: Any) -> tuple[int | None, str]:
        """Run a MAVSDK blocking call; map its result enum to a MAV_RESULT."""
        from mavsdk import MavsdkError

        try:
            method(*args)
        except MavsdkError as e:
            name = getattr(getattr(e, "result", None), "name", "FAILED")
            return _RESULT_BY_NAME.get(name, MAV_RESULT_FAILED), name
        return MAV_RESULT_ACCEPTED, ""

    def _direct_command(self, command: int, params: tuple[float, ...]) -> tuple[int | None, str]:
        from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkMessage

        p = list(params) + [0.0] * (7 - len(params))
        fields = {"target_system": self.settings.target_sysid,
                  "target_component": self.settings.target_compid, "command": command,
                  "confirmation": 0,
                  # libmav reads JSON null as NaN (PX4's "unset"); NaN is not JSON, and the
                  # string "nan" would silently become 0.0 (lat/lon 0!)
                  **{f"param{i + 1}": p[i] if math.isfinite(p[i]) else None
                     for i in range(7)}}
        msg = MavlinkMessage("COMMAND_LONG", self.settings.own_sysid,
                             self.settings.resolved_own_compid, self.settings.target_sysid,
                             self.settings.target_compid, json.dumps(fields))
        try:
            ack = self._plugins["direct"].send_command(msg)
        except MavlinkDirectError as e:
            return None, e.result.name
        return int(json.loads(ack.fields_json)["result"]), ""

    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        if len(params) > 7 or not all(isinstance(x, int | float) for x in params):
            raise ValueError(f"COMMAND_LONG takes up to 7 numeric params, got {params!r}")
        fp = tuple(float(x) for x in params)
        return self._submit(command, lambda: self._direct_command(command, fp))

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        """A plain DO_SET_MODE through MavlinkDirect (ValueError for a mode the dialect has
        not). To fly offboard use :meth:`offboard_start_async` (MAVSDK's Offboard.start(),
        which also arms MAVSDK's own mode watch); ArduCopter takes GUIDED here first to arm
        and take off."""
        dv = self._dialect_vehicle()
        if dv is None or dv[0] == "unknown":
            return resolved_future(CommandResult(MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                                 "autopilot dialect not known yet"))
        params = mode_params(dv[0], dv[1], name)
        return self._submit(MAV_CMD_DO_SET_MODE,
                            lambda: self._direct_command(MAV_CMD_DO_SET_MODE, params))

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        if force:
            return self.send_command_async(MAV_CMD_COMPONENT_ARM_DISARM, (1.0, ARM_FORCE_MAGIC))
        return self._submit(MAV_CMD_COMPONENT_ARM_DISARM,
                            lambda: self._call(self._plugins["action"].arm))

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        if force:
            return self.send_command_async(MAV_CMD_COMPONENT_ARM_DISARM, (0.0, ARM_FORCE_MAGIC))
        return self._submit(MAV_CMD_COMPONENT_ARM_DISARM,
                            lambda: self._call(self._plugins["action"].disarm))

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        """MAV_CMD_NAV_TAKEOFF through MavlinkDirect with the pymavlink backend's params
        (PX4: AMSL from the home altitude); Action.takeoff would need the PX4 parameter
        MIS_TAKEOFF_ALT, which not every autopilot has."""
        with self._lock:
            home = self._state.home_alt_amsl_m
        return self.send_command_async(MAV_CMD_NAV_TAKEOFF,
                                       takeoff_params(self._dialect_vehicle(), alt_m, home))

    def land_async(self) -> Future[CommandResult]:
        dv = self._dialect_vehicle()
        if dv is not None and dv[1] == "rover":
            return self.set_mode_async(modes.HOLD_MODE.get((dv[0], "rover"), "HOLD"))
        return self._submit(MAV_CMD_NAV_LAND, lambda: self._call(self._plugins["action"].land))

    def offboard_start_async(self) -> Future[CommandResult]:
        """Offboard.start(): needs a send_velocity first (else DENIED, NO_SETPOINT_SET)."""
        return self._submit(MAV_CMD_DO_SET_MODE,
                            lambda: self._call(self._plugins["offboard"].start))

    def offboard_stop_async(self) -> Future[CommandResult]:
        """Offboard.stop(): MAVSDK stops re-sending and switches to its hold mode."""
        def run() -> tuple[int | None, str]:
            res = self._call(self._plugins["offboard"].stop)
            self.stop_setpoints()
            return res

        return self._submit(MAV_CMD_DO_SET_MODE, run)

    # ---------------------------------------------------------------- state
    def offboard_active(self) -> bool:
        """MAVSDK's own view: True while it streams offboard setpoints in offboard mode."""
        off = self._plugins.get("offboard")
        return bool(off is not None and off.is_active())

    @property
    def stats(self) -> LinkStats:
        c = dict(self._counts)
        return LinkStats(received=c["received"], setpoints_sent=c["setpoints_sent"],
                         heartbeats_sent=c["heartbeats_sent"],
                         commands_sent=c["commands_sent"],
                         command_timeouts=c["command_timeouts"],
                         watchdog_trips=c["watchdog_trips"])

    # ---------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Stop the watchdog, wait for commands in flight (bounded by MAVSDK's own
        timeouts), resolve the rest as "link closed", then destroy MAVSDK."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._pool.shutdown(wait=True, cancel_futures=True)
        for fut, command in list(self._outstanding.items()):
            if not fut.done():
                fut.set_result(CommandResult(command, None, 0, 0.0, "link closed"))
        self._mavsdk.destroy()
        self._cfg.destroy()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
