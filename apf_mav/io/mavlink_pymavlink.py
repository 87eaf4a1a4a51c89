"""The pymavlink backend of :class:`apf_mav.io.mavlink_link.VehicleLink`.

- Transport from pymavlink's ``mavutil`` (udpin/udpout/tcp/tcpin/serial), but the codec
  is our own :class:`apf_mav.io.signing.SecureMAVLink` (MAVLink 2 forced whatever the
  ``MAVLINK20`` environment says, signature checked before timestamps).
- One receive thread: reads the transport, decodes, keeps the pinned autopilot's
  telemetry, matches COMMAND_ACKs and drives command retries (every 50 ms at most).
- mavutil's own bookkeeping (``post_message``, which locks onto the first heartbeat it
  sees) is not used: only traffic from (target_sysid, target_compid) counts.
- Sends (setpoints, heartbeats, commands) go through one lock, so the packet sequence
  and the signing timestamp stay consistent across threads.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_mav.io import modes
from apf_mav.io.mavlink_link import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_TAKEOFF,
    MAV_RESULT_IN_PROGRESS,
    AutopilotStateView,
    BlockingCommands,
    CommandResult,
    ConnectionSpec,
    LinkError,
    LinkSettings,
    LinkState,
    LinkStats,
    accel_allowed,
    check_vector,
    dialect_of,
    resolved_future,
    vehicle_of,
)
from apf_mav.io.signing import (
    SecureMAVLink,
    SigningKeyError,
    advance_clock,
    enable_signing,
    load_key,
)

log = logging.getLogger(__name__)

POLL_S = 0.05  # receive thread wake-up: bounds command-retry timing jitter
RECONNECT_S = 1.0  # tcpout: one reconnect attempt per second after the autopilot left
_MAX_READS_PER_WAKE = 256


def open_transport(spec: ConnectionSpec, sysid: int, compid: int) -> Any:
    """A mavutil transport for ``spec``; LinkError with the reason on failure.

    mavutil binds udpin ports with SO_REUSEADDR, so a second companion on the same port
    would bind too and silently share (or steal) the autopilot's packets: a probe bind
    without it refuses that first."""
    if spec.scheme == "udpin":
        _probe_udp_port(spec)
    try:
        if spec.scheme == "serial":
            return mavutil.mavlink_connection(spec.mavutil_device(), baud=spec.port,
                                              source_system=sysid, source_component=compid)
        return mavutil.mavlink_connection(spec.mavutil_device(), source_system=sysid,
                                          source_component=compid, retries=0)
    except ImportError as e:
        raise LinkError(f"cannot open {spec.mavsdk_url()}: serial links need pyserial "
                        f"(pip install pyserial): {e}") from e
    except OSError as e:
        raise LinkError(f"cannot open {spec.mavsdk_url()}: {e.strerror or e}") from e


def _probe_udp_port(spec: ConnectionSpec) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((spec.host, spec.port))
        except OSError as e:
            raise LinkError(f"cannot open {spec.mavsdk_url()}: {e.strerror or e} (another "
                            "companion or ground station already listening there?)") from e


# --------------------------------------------------------------------------------------
# Commands: COMMAND_LONG with retries, ACK matched on command id from the pinned sender
# --------------------------------------------------------------------------------------

@dataclass(slots=True)
class _Pending:
    command: int
    params: tuple[float, ...]
    future: Future[CommandResult]
    started_s: float
    deadline_s: float
    attempts: int = 1
    in_progress: bool = False


class CommandTracker:
    """Outstanding commands, one per command id (a resend of the same id supersedes).

    ``send(command, confirmation, params)`` transmits one COMMAND_LONG. Futures are
    resolved outside the lock, so a done-callback may issue a new command.
    """

    def __init__(self, send: Any, timeout_s: float, retries: int,
                 in_progress_timeout_s: float) -> None:
        self._send = send
        self._timeout_s = timeout_s
        self._retries = retries
        self._in_progress_timeout_s = in_progress_timeout_s
        self._lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self.timeouts = 0
        self.sent = 0

    def submit(self, command: int, params: tuple[float, ...]) -> Future[CommandResult]:
        now = time.monotonic()
        fut: Future[CommandResult] = Future()
        with self._lock:
            old = self._pending.pop(command, None)
            self._pending[command] = _Pending(command, params, fut, now, now + self._timeout_s)
            self._send(command, 0, params)
            self.sent += 1
        if old is not None:
            _resolve(old, None, "superseded by the same command sent again")
        return fut

    def on_ack(self, command: int, result: int) -> None:
        with self._lock:
            p = self._pending.get(command)
            if p is None:
                return
            if result == MAV_RESULT_IN_PROGRESS:
                p.in_progress = True
                p.deadline_s = time.monotonic() + self._in_progress_timeout_s
                return
            del self._pending[command]
        _resolve(p, result, "")

    def poll(self) -> None:
        """Resend what timed out, give up after the retries (call often)."""
        now = time.monotonic()
        done: list[_Pending] = []
        with self._lock:
            for cmd, p in list(self._pending.items()):
                if now < p.deadline_s:
                    continue
                if p.in_progress or p.attempts > self._retries:
                    del self._pending[cmd]
                    done.append(p)
                    continue
                self._send(cmd, p.attempts, p.params)  # confirmation = resend count
                self.sent += 1
                p.attempts += 1
                p.deadline_s = now + self._timeout_s
        for p in done:
            self.timeouts += 1
            what = "no final ACK after IN_PROGRESS" if p.in_progress else "no ACK"
            _resolve(p, None, f"{what} within {now - p.started_s:.2f} s "
                              f"({p.attempts} attempt(s))")

    def close(self) -> None:
        with self._lock:
            pending = list(self._pending.values())
            self._pending.clear()
        for p in pending:
            _resolve(p, None, "link closed")


def _resolve(p: _Pending, result: int | None, detail: str) -> None:
    if not p.future.done():
        p.future.set_result(CommandResult(p.command, result, p.attempts,
                                          time.monotonic() - p.started_s, detail))


# --------------------------------------------------------------------------------------
# Telemetry state (mutated by the receive thread under a lock)
# --------------------------------------------------------------------------------------



_LANDED = {1: True, 2: False, 3: False, 4: False}  # MAV_LANDED_STATE (0 = unknown)


class PymavlinkLink(AutopilotStateView, BlockingCommands):
    """VehicleLink over pymavlink (see the module docstring).

    Parameters
    ----------
    settings : LinkSettings
        ``backend`` must be ``pymavlink``.
    """

    def __init__(self, settings: LinkSettings) -> None:
        self.settings = settings
        try:
            key = load_key(settings.signing_key_file, settings.signing_key_env)
        except SigningKeyError as e:
            raise LinkError(str(e)) from e
        self._signing = key is not None
        self._conn = open_transport(settings.connection, settings.own_sysid,
                                    settings.resolved_own_compid)
        mav = SecureMAVLink(self._conn, srcSystem=settings.own_sysid,
                            srcComponent=settings.resolved_own_compid)
        mav.robust_parsing = True
        self._conn.mav = mav  # replace mavutil's codec: MAVLink 2, our check_signature
        self._conn.first_byte = False  # and never let mavutil swap it back
        self._conn.WIRE_PROTOCOL_VERSION = "2.0"
        if key is not None:
            enable_signing(mav, key, settings.link_id, settings.accept_unsigned)
        self._mav: SecureMAVLink = mav
        self._t0 = time.monotonic()
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._state_cond = self._cond  # AutopilotStateView reads the state under it
        self._state = LinkState()
        self._counts = dict.fromkeys(("sent", "received", "setpoints_sent", "heartbeats_sent",
                                      "foreign", "bad_data", "unsigned_rejected",
                                      "signed_bad"), 0)
        self._commands = CommandTracker(self._send_command_long, settings.command_timeout_s,
                                        settings.command_retries,
                                        settings.in_progress_timeout_s)
        self._down_since: float | None = None  # tcpout: when the stream was lost
        self._last_reconnect_s = 0.0
        if settings.connection.scheme in ("tcpout", "tcpin"):
            # mavtcp print()s on EOF/reset; this link logs and reconnects itself
            self._conn.handle_eof = lambda: None
            self._conn.handle_disconnect = lambda: None
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()
        log.info("pymavlink link on %s as %d/%d, autopilot pinned to %d/%d, signing %s",
                 settings.url, settings.own_sysid, settings.resolved_own_compid,
                 settings.target_sysid, settings.target_compid,
                 "on" if self._signing else "off")

    # ---------------------------------------------------------------- sending
    def _send(self, msg: Any, kind: str | None = None) -> None:
        if self._closed:
            raise LinkError("the MAVLink link is closed")
        with self._send_lock:
            advance_clock(self._mav)
            self._mav.send(msg)
            self._counts["sent"] += 1
            if kind is not None:
                self._counts[kind] += 1

    def _send_command_long(self, command: int, confirmation: int,
                           params: tuple[float, ...]) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        msg = self._mav.command_long_encode(self.settings.target_sysid,
                                            self.settings.target_compid, command,
                                            confirmation, *p)
        try:
            self._send(msg)
        except LinkError:
            log.debug("command %d not sent: link closed", command)

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    def send_velocity(self, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray | None = None,
                      ) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED; see VehicleLink."""
        vel = check_vector("vel_ned_m_s", vel_ned_m_s)
        acc = None if acc_ned_m_s2 is None else check_vector("acc_ned_m_s2", acc_ned_m_s2)
        with self._cond:
            dialect = dialect_of(self._state.autopilot)
            vehicle = vehicle_of(self._state.mav_type)
        if acc is not None and accel_allowed(dialect, vehicle):
            mask, a = modes.MASK_VELOCITY_ACCEL, acc
        else:
            mask, a = modes.MASK_VELOCITY, np.zeros(3)
        msg = self._mav.set_position_target_local_ned_encode(
            self._time_boot_ms(), self.settings.target_sysid, self.settings.target_compid,
            modes.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0,
            float(vel[0]), float(vel[1]), float(vel[2]),
            float(a[0]), float(a[1]), float(a[2]), 0.0, 0.0)
        self._send(msg, "setpoints_sent")

    def stop_setpoints(self) -> None:
        """Nothing to stop: this backend sends a setpoint only when asked."""

    def send_heartbeat(self, state_ok: bool) -> None:
        status = mavlink2.MAV_STATE_ACTIVE if state_ok else mavlink2.MAV_STATE_CRITICAL
        self._send(self._mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                                              mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, status),
                   "heartbeats_sent")

    # ---------------------------------------------------------------- commands
    def send_command_async(self, command: int, params: tuple[float, ...] = (),
                           ) -> Future[CommandResult]:
        if len(params) > 7 or not all(isinstance(x, int | float) for x in params):
            raise ValueError(f"COMMAND_LONG takes up to 7 numeric params, got {params!r}")
        if self._closed:
            return resolved_future(CommandResult(command, None, 0, 0.0, "link closed"))
        return self._commands.submit(command, tuple(float(x) for x in params))

    def set_mode_async(self, name: str) -> Future[CommandResult]:
        """DO_SET_MODE for ``name`` (a mode of :mod:`apf_mav.io.modes` for the autopilot's
        dialect and vehicle). ValueError for a name the dialect has not; a result with
        ``result=None`` if no heartbeat was heard yet (dialect unknown)."""
        dv = self._dialect_vehicle()
        if dv is None or dv[0] == "unknown":
            return resolved_future(CommandResult(MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                                 "autopilot dialect not known yet"))
        return self.send_command_async(MAV_CMD_DO_SET_MODE, mode_params(dv[0], dv[1], name))

    def arm_async(self, force: bool = False) -> Future[CommandResult]:
        return self.send_command_async(MAV_CMD_COMPONENT_ARM_DISARM,
                                       (1.0, ARM_FORCE_MAGIC if force else 0.0))

    def disarm_async(self, force: bool = False) -> Future[CommandResult]:
        return self.send_command_async(MAV_CMD_COMPONENT_ARM_DISARM,
                                       (0.0, ARM_FORCE_MAGIC if force else 0.0))

    def takeoff_async(self, alt_m: float) -> Future[CommandResult]:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` metres above home. ArduPilot: param7 = alt_m.
        PX4 reads param7 as AMSL: home altitude (HOME_POSITION) + alt_m, or NaN (PX4's
        MIS_TAKEOFF_ALT) while no HOME_POSITION was heard."""
        with self._cond:
            home = self._state.home_alt_amsl_m
        return self.send_command_async(MAV_CMD_NAV_TAKEOFF,
                                       takeoff_params(self._dialect_vehicle(), alt_m, home))

    def land_async(self) -> Future[CommandResult]:
        """The LAND mode (PX4 AUTO_LAND, ArduPilot LAND); a rover holds instead."""
        dv = self._dialect_vehicle()
        if dv is not None and dv[1] == "rover":
            return self.set_mode_async(modes.HOLD_MODE.get((dv[0], "rover"), "HOLD"))
        return self.set_mode_async(modes.LAND_MODE.get(dv[0] if dv else "px4", "LAND"))

    def offboard_start_async(self) -> Future[CommandResult]:
        """OFFBOARD (PX4) or GUIDED (ArduPilot). PX4 needs setpoints streaming first."""
        dv = self._dialect_vehicle()
        if dv is None or dv[0] == "unknown":
            return resolved_future(CommandResult(MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                                 "autopilot dialect not known yet"))
        return self.set_mode_async(modes.OFFBOARD_MODE[dv[0]])

    def offboard_stop_async(self) -> Future[CommandResult]:
        """Hand over to the hold mode (PX4 LOITER, Copter BRAKE, Rover HOLD)."""
        dv = self._dialect_vehicle()
        if dv is None or dv[0] == "unknown":
            return resolved_future(CommandResult(MAV_CMD_DO_SET_MODE, None, 0, 0.0,
                                                 "autopilot dialect not known yet"))
        return self.set_mode_async(modes.HOLD_MODE[(dv[0], _hold_kind(dv[1]))])

    # ---------------------------------------------------------------- receiving
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._receive_once()
                self._commands.poll()
            except (OSError, ValueError) as e:
                if self._stop.is_set():
                    break
                if self._down_since is None:
                    log.warning("MAVLink receive error on %s: %s", self.settings.url, e)
                if self.settings.connection.scheme == "tcpout":
                    self._mark_down()
                self._stop.wait(POLL_S)

    def _receive_once(self) -> None:
        if self._down_since is not None:
            self._try_reconnect()
            return
        port = getattr(self._conn, "port", None)
        fd = port.fileno() if port is not None and hasattr(port, "fileno") else self._conn.fd
        if fd is None:  # nothing to select on (e.g. some serial ports): poll
            self._stop.wait(POLL_S)
            self._drain()
            return
        if select.select([fd], [], [], POLL_S)[0] and self._drain() == 0 \
                and self.settings.connection.scheme != "udpin" \
                and self.settings.connection.scheme != "udpout":
            # readable yet no bytes: the stream's other end closed
            if self.settings.connection.scheme == "tcpout":
                log.warning("the autopilot closed %s; reconnecting every %.0f s",
                            self.settings.url, RECONNECT_S)
                self._mark_down()
            elif self.settings.connection.scheme == "tcpin":
                log.warning("the autopilot left %s; waiting for it to connect again",
                            self.settings.url)
                with self._send_lock:
                    self._conn.port.close()
                    self._conn.port = None  # mavtcpin accepts the next client
                    self._conn.fd = self._conn.listen.fileno()
            else:
                self._stop.wait(10 * POLL_S)  # never spin on a dead stream

    def _mark_down(self) -> None:
        if self._down_since is None:
            self._down_since = time.monotonic()
            self._last_reconnect_s = self._down_since
        port = getattr(self._conn, "port", None)
        if port is not None:
            with self._send_lock:
                port.close()
                self._conn.port = None  # mavtcp.write then drops packets quietly

    def _try_reconnect(self) -> None:
        if time.monotonic() - self._last_reconnect_s < RECONNECT_S:
            self._stop.wait(POLL_S)
            return
        self._last_reconnect_s = time.monotonic()
        try:
            with self._send_lock:
                self._conn.do_connect()  # one attempt (retries=0)
        except OSError as e:
            log.debug("reconnect to %s failed: %s", self.settings.url, e)
            return
        self._mav.buf = bytearray()  # drop a partial packet from the old stream
        self._mav.buf_index = 0
        self._down_since = None
        log.info("reconnected to %s", self.settings.url)

    def _drain(self) -> int:
        """Read and handle what is there; returns the number of bytes read."""
        total = 0
        stream = self.settings.connection.scheme in ("tcpout", "tcpin", "serial")
        for _ in range(_MAX_READS_PER_WAKE):
            data = self._conn.recv(4096) if stream else self._conn.recv()
            if not data:
                break
            total += len(data)
            for msg in self._mav.parse_buffer(bytearray(data)) or ():
                self._handle(msg)
        return total

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self._count_bad(msg)
            return
        self._counts["received"] += 1
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.settings.target_sysid,
                                                              self.settings.target_compid):
            self._counts["foreign"] += 1
            return
        if self._signing and not msg.get_signed():
            return  # accepted unsigned by policy: logged only, never state or liveness
        now = time.monotonic()
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, now)
        elif mtype == "LOCAL_POSITION_NED":
            with self._cond:
                self._state.pos = (msg.x, msg.y, msg.z)
                self._state.vel = (msg.vx, msg.vy, msg.vz)
                self._state.pos_time_s = now
                self._cond.notify_all()
        elif mtype == "EXTENDED_SYS_STATE":
            with self._cond:
                self._state.landed = _LANDED.get(msg.landed_state)
        elif mtype == "COMMAND_ACK":
            self._commands.on_ack(msg.command, msg.result)
        elif mtype == "HOME_POSITION":
            with self._cond:
                self._state.home_alt_amsl_m = msg.altitude / 1000.0
        elif mtype == "STATUSTEXT":
            log.info("autopilot says: %s", msg.text)

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        with self._cond:
            s = self._state
            s.hb_time_s = now
            s.custom_mode = msg.custom_mode
            s.base_mode = msg.base_mode
            s.autopilot = msg.autopilot
            s.mav_type = msg.type
            self._cond.notify_all()

    def _count_bad(self, msg: Any) -> None:
        if msg.reason == "Invalid signature":
            data = bytes(msg.data)
            signed = len(data) > 2 and data[0] == 0xFD and bool(data[2] & 0x01)
            self._counts["signed_bad" if signed else "unsigned_rejected"] += 1
        else:
            self._counts["bad_data"] += 1

    # ---------------------------------------------------------------- state
    @property
    def stats(self) -> LinkStats:
        c = dict(self._counts)
        sig = self._mav.signing
        return LinkStats(
            sent=c["sent"], received=c["received"], setpoints_sent=c["setpoints_sent"],
            heartbeats_sent=c["heartbeats_sent"], commands_sent=self._commands.sent,
            command_timeouts=self._commands.timeouts, foreign=c["foreign"],
            bad_data=c["bad_data"], signed_ok=sig.goodsig_count,
            signed_bad=c["signed_bad"], unsigned_rejected=c["unsigned_rejected"],
            unsigned_accepted=sig.unsigned_count)

    # ---------------------------------------------------------------- lifecycle
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._commands.close()
        try:
            if not (self.settings.connection.scheme == "tcpout" and self._conn.port is None):
                self._conn.close()
        except OSError as e:
            log.debug("closing transport: %s", e)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _hold_kind(vehicle: str) -> str:
    """Mode tables know multicopter and rover; anything else uses the multicopter table."""
    return "rover" if vehicle == "rover" else "multicopter"


def takeoff_params(dv: tuple[str, str] | None, alt_m: float,
                   home_alt_amsl_m: float | None) -> tuple[float, ...]:
    """NAV_TAKEOFF params (see ``takeoff_async``); ValueError unless 0 < alt_m finite."""
    if not (math.isfinite(alt_m) and alt_m > 0.0):
        raise ValueError(f"takeoff altitude must be finite and > 0 m, got {alt_m}")
    if dv is not None and dv[0] == "px4":
        nan = float("nan")
        if home_alt_amsl_m is None:
            log.warning("no HOME_POSITION yet: PX4 takes off to MIS_TAKEOFF_ALT")
            return (0.0, 0.0, 0.0, nan, nan, nan, nan)
        return (0.0, 0.0, 0.0, nan, nan, nan, home_alt_amsl_m + float(alt_m))
    return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(alt_m))


def mode_params(dialect: str, vehicle: str, name: str) -> tuple[float, ...]:
    """DO_SET_MODE params for ``name``: PX4 (1, main, sub), ArduPilot (1, mode number)."""
    table = modes.mode_table(dialect, _hold_kind(vehicle))
    if name not in table:
        raise ValueError(f"mode {name!r} is not a {dialect} {vehicle} mode; "
                         f"known: {', '.join(sorted(table))}")
    custom = table[name]
    flag = float(modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if dialect == "px4":
        main, sub = modes.px4_decode(custom)
        return (flag, float(main), float(sub))
    return (flag, float(custom))
