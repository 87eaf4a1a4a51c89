"""The pymavlink backend of :class:`~apf_mav.io.mavlink.interfaces.VehicleLink`.

- Transport: our own (:mod:`apf_mav.io.mavlink.transport`: UDP pinned to the
  autopilot's address, TCP client/server, serial); codec: pymavlink's generated MAVLink 2
  (ardupilotmega) parser and encoders, as :class:`~apf_mav.io.mavlink.signing.SecureMAVLink`
  (signature checked before timestamps). mavutil is not used.
- One receive thread: waits on the transport (50 ms at most), parses each UDP datagram
  on its own, keeps the pinned autopilot's state (:class:`~apf_mav.io.mavlink.state.AutopilotView`,
  values checked where they enter), matches COMMAND_ACKs and drives command retries.
  A datagram the parser chokes on is counted (``parse_errors``), never fatal.
- Only traffic from (target_sysid, target_compid) counts; with signing, only signed
  traffic (accepted-unsigned names are logged only).
- Sends (setpoints, heartbeats, commands) go through one lock, so the packet sequence
  and the signing timestamp stay consistent across threads; they never block.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import Future
from typing import Any

import numpy as np

from apf_mav.io.mavlink import protocol as p
from apf_mav.io.mavlink.commands import CommandTracker
from apf_mav.io.mavlink.interfaces import VehicleLink
from apf_mav.io.mavlink.settings import Address, LinkSettings
from apf_mav.io.mavlink.signing import (
    SecureMAVLink,
    SigningKeyError,
    advance_clock,
    enable_signing,
    load_key,
)
from apf_mav.io.mavlink.state import AutopilotView
from apf_mav.io.mavlink.transport import open_transport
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

POLL_S = 0.05  # receive thread wake-up: bounds command-retry timing jitter


class PymavlinkLink(VehicleLink):
    """VehicleLink over pymavlink's codec (see the module docstring).

    Raises
    ------
    LinkError
        The transport cannot be opened (port in use, device missing, TCP refused) or the
        signing key cannot be loaded; the message says what to fix.
    """

    def __init__(self, settings: LinkSettings) -> None:
        self.settings = settings
        try:
            key = load_key(settings.signing_key_file, settings.signing_key_env)
        except SigningKeyError as e:
            raise LinkError(str(e)) from e
        self._signing = key is not None
        self._stats = LinkStats()
        self._transport = open_transport(settings, self._stats)
        mav = SecureMAVLink(self._transport, srcSystem=settings.own_sysid,
                            srcComponent=settings.resolved_own_compid)
        mav.robust_parsing = True
        if key is not None:
            enable_signing(mav, key, settings.link_id, settings.accept_unsigned)
        self._mav = mav
        self._view = AutopilotView(settings, self._stats)
        self._t0 = time.monotonic()
        self._send_lock = threading.Lock()
        self._commands = CommandTracker(self._send_command_long, settings.command_timeout_s,
                                        settings.command_retries,
                                        settings.in_progress_timeout_s)
        self._stop = threading.Event()
        self._closed = False
        self._origin_asked_s = -float("inf")
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()
        log.info("pymavlink link on %s as %d/%d, autopilot pinned to %d/%d, signing %s",
                 settings.url, settings.own_sysid, settings.resolved_own_compid,
                 settings.target_sysid, settings.target_compid,
                 "on" if self._signing else "off")

    # ---------------------------------------------------------------- telemetry
    def telemetry(self) -> Telemetry | None:
        return self._view.telemetry()

    def autopilot_alive(self) -> bool:
        return self._view.autopilot_alive()

    def wait_autopilot(self, timeout_s: float) -> bool:
        return self._view.wait_autopilot(timeout_s)

    # ---------------------------------------------------------------- sending
    def _send(self, msg: Any, kind: str = "") -> None:
        if self._closed:
            raise LinkError("the MAVLink link is closed")
        with self._send_lock:
            advance_clock(self._mav)
            self._mav.send(msg)  # -> transport.write (counts unsent/refused itself)
            self._stats.sent += 1
            if kind == "setpoint":
                self._stats.setpoints_sent += 1
            elif kind == "heartbeat":
                self._stats.heartbeats_sent += 1
            elif kind == "command":
                self._stats.commands_sent += 1

    def _send_command_long(self, command: int, confirmation: int,
                           params: tuple[float, ...]) -> None:
        full = [float(x) for x in params] + [0.0] * (7 - len(params))
        msg = self._mav.command_long_encode(self.settings.target_sysid,
                                            self.settings.target_compid, command,
                                            confirmation, *full)
        try:
            self._send(msg, "command")
        except LinkError:
            log.debug("command %d not sent: link closed", command)

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      yaw: YawTarget | None = None) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED; see SetpointSink."""
        vel = check_vector("vel_ned_m_s", vel_ned_m_s)
        acc = None if acc_ned_m_s2 is None else check_vector("acc_ned_m_s2", acc_ned_m_s2)
        dv = self._view.dialect_vehicle()
        use_acc = acc is not None and (dv is None or p.accel_allowed(*dv))
        a = acc if use_acc and acc is not None else np.zeros(3)
        if yaw is not None and dv is not None and not p.yaw_honoured(*dv):
            yaw = None  # a rover: PX4 ignores it, ArduPilot steers along the velocity
        angle = yaw.yaw_rad if yaw is not None else None
        rate = yaw.yaw_rate_rad_s if yaw is not None else None
        mask = p.velocity_mask(use_acc, angle is not None, rate is not None)
        msg = self._mav.set_position_target_local_ned_encode(
            self._time_boot_ms(), self.settings.target_sysid, self.settings.target_compid,
            p.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0,
            float(vel[0]), float(vel[1]), float(vel[2]),
            float(a[0]), float(a[1]), float(a[2]), float(angle or 0.0), float(rate or 0.0))
        self._send(msg, "setpoint")

    def _request_origin(self, now: float) -> None:
        """Ask for GPS_GLOBAL_ORIGIN / HOME_POSITION while not heard (every
        ``origin_request_s``); fire and forget (an ACK is matched to no command)."""
        every = self.settings.origin_request_s
        if every <= 0.0 or now - self._origin_asked_s < every or self._closed \
                or self._view.dialect_vehicle() is None:
            return
        self._origin_asked_s = now
        gps_missing, home_missing = self._view.origin_requested()
        for missing, msg_id in ((gps_missing, p.MSG_ID_GPS_GLOBAL_ORIGIN),
                                (home_missing, p.MSG_ID_HOME_POSITION)):
            if missing:
                self._send_command_long(p.MavCmd.REQUEST_MESSAGE, 0, (float(msg_id),))

    def stop_setpoints(self) -> None:
        """Nothing to stop: this backend sends a setpoint only when asked."""

    def send_heartbeat(self, state_ok: bool) -> None:
        status = p.MAV_STATE_ACTIVE if state_ok else p.MAV_STATE_CRITICAL
        self._send(self._mav.heartbeat_encode(p.MAV_TYPE_ONBOARD_CONTROLLER,
                                              p.MAV_AUTOPILOT_INVALID, 0, 0, status),
                   "heartbeat")

    # ---------------------------------------------------------------- commands
    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        if len(params) > 7 or not all(isinstance(x, int | float) for x in params):
            raise ValueError(f"COMMAND_LONG takes up to 7 numeric params, got {params!r}")
        if self._closed:
            return resolved_future(CommandResult(command, None, 0, 0.0, "link closed"))
        return self._commands.submit(command, tuple(float(x) for x in params))

    def _mode_command(self, name: str | None) -> Future[CommandResult]:
        dv = self._view.dialect_vehicle()
        if dv is None or dv[0] == "unknown":
            return resolved_future(CommandResult(p.MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                                 "autopilot dialect not known yet"))
        dialect, vehicle = dv
        if name is None:  # the hold mode
            name = p.HOLD_MODE[(dialect, p.table_kind(vehicle))]
        return self.send_command_async(p.MAV_CMD_DO_SET_MODE,
                                       p.mode_params(dialect, vehicle, name))

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        return self._mode_command(name)

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        return self.send_command_async(p.MAV_CMD_COMPONENT_ARM_DISARM,
                                       (1.0, p.ARM_FORCE_MAGIC if force else 0.0))

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        return self.send_command_async(p.MAV_CMD_COMPONENT_ARM_DISARM,
                                       (0.0, p.ARM_FORCE_MAGIC if force else 0.0))

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        dv = self._view.dialect_vehicle()
        home = self._view.home_alt_amsl_m()
        if dv is not None and dv[0] == "px4" and home is None:
            log.warning("no HOME_POSITION yet: PX4 takes off to MIS_TAKEOFF_ALT")
        return self.send_command_async(
            p.MAV_CMD_NAV_TAKEOFF, p.takeoff_params(dv[0] if dv else None, alt_m, home))

    def land_async(self) -> Future[CommandResult]:
        dv = self._view.dialect_vehicle()
        if dv is not None and dv[1] == "rover":
            return self._mode_command(None)
        return self._mode_command(p.LAND_MODE.get(dv[0] if dv else "px4", "LAND"))

    def offboard_start_async(self) -> Future[CommandResult]:
        dv = self._view.dialect_vehicle()
        return self._mode_command(p.OFFBOARD_MODE.get(dv[0], "") if dv else "")

    def offboard_stop_async(self) -> Future[CommandResult]:
        return self._mode_command(None)

    # ---------------------------------------------------------------- receiving
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                if self._transport.service(time.monotonic()):
                    self._mav.discard_partial()  # a new stream: no half packet from the old
                if self._transport.wait_readable(POLL_S):
                    for data, source in self._transport.receive():
                        self._on_chunk(data, source)
                self._commands.poll()
                self._request_origin(time.monotonic())
            except OSError as e:  # the transport failed in a way it did not handle itself
                if self._stop.is_set():
                    break
                log.warning("MAVLink receive error on %s: %s", self.settings.url, e)
                self._stop.wait(POLL_S)

    def _on_chunk(self, data: bytes, source: Address | None) -> None:
        if self._transport.datagram:
            self._mav.discard_partial()
        try:
            msgs = self._mav.parse_buffer(bytearray(data)) or ()
        except Exception as e:  # hostile bytes must never stop the receive thread
            self._stats.parse_errors += 1
            self._mav.discard_partial()
            log.debug("unparsable input from %s: %s: %s", source, type(e).__name__, e)
            return
        now = time.monotonic()
        for msg in msgs:
            self._handle(msg, source, now)

    def _handle(self, msg: Any, source: Address | None, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self._count_bad(msg)
            return
        self._stats.received += 1
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.settings.target_sysid,
                                                              self.settings.target_compid):
            self._stats.foreign += 1
            return
        if self._signing:
            if not msg.get_signed():
                self._stats.unsigned_accepted += 1
                return  # accepted unsigned by policy: logged only, never state or liveness
            self._stats.signed_ok += 1
        if mtype == "HEARTBEAT":
            if self._transport.autopilot_heard(source, now):
                self._view.on_heartbeat(msg.custom_mode, msg.base_mode, msg.autopilot,
                                        msg.type, now)
            return
        if not self._transport.source_ok(source):
            self._stats.foreign_address += 1
            return
        if mtype == "LOCAL_POSITION_NED":
            self._view.on_local_position(msg.time_boot_ms, (msg.x, msg.y, msg.z),
                                         (msg.vx, msg.vy, msg.vz), now)
        elif mtype == "EXTENDED_SYS_STATE":
            self._view.on_landed(msg.landed_state)
        elif mtype == "COMMAND_ACK":
            self._commands.on_ack(msg.command, msg.result)
        elif mtype == "HOME_POSITION":
            self._view.on_home_position(msg.latitude, msg.longitude, msg.altitude,
                                        (msg.x, msg.y, msg.z))
        elif mtype == "GPS_GLOBAL_ORIGIN":
            self._view.on_global_origin(msg.latitude, msg.longitude, msg.altitude)
        elif mtype == "ATTITUDE":
            self._view.on_attitude(msg.yaw)
        elif mtype == "STATUSTEXT":
            log.info("autopilot says: %s", msg.text)

    def _count_bad(self, msg: Any) -> None:
        if msg.reason == "Invalid signature":
            data = bytes(msg.data)
            signed = len(data) > 2 and data[0] == 0xFD and bool(data[2] & 0x01)
            if signed:
                self._stats.signed_bad += 1
            else:
                self._stats.unsigned_rejected += 1
        else:
            self._stats.bad_data += 1

    # ---------------------------------------------------------------- state
    @property
    def stats(self) -> LinkStats:
        s = self._stats.snapshot()
        s.command_timeouts = self._commands.timeouts
        return s

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._commands.close()
        self._transport.close()
