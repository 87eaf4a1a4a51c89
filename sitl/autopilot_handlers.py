"""The mock autopilot's answers to commands, mode changes, parameters and TIMESYNC.

A mixin of :class:`sitl.autopilot.MockAutopilot` (it provides ``_logic`` under ``_lock``,
``_send``, ``_enc``, ``_streams``, ``_snapshot``, ``_build``, ``params``, ``config``,
``now_s``). Replies (COMMAND_ACK, PARAM_VALUE of a read, requested messages) go to the
sender only; PARAM_VALUE after a PARAM_SET goes to every peer.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl import commands as cmd
from sitl import telemetry as tm
from sitl.autopilot_config import AutopilotConfig
from sitl.flight import FlightLogic
from sitl.mavlink_endpoint import PeerKey
from sitl.params import ParamStore
from sitl.rules import ACCEPTED, DENIED, SEV_WARNING
from sitl.streams import StreamSchedule

log = logging.getLogger(__name__)


class HandlersMixin:
    """Message handlers (see the module docstring)."""

    config: AutopilotConfig
    params: ParamStore
    _logic: FlightLogic
    _lock: threading.Lock
    _enc: mavlink.MAVLink
    _streams: StreamSchedule

    def _send(self, msg: mavlink.MAVLink_message, to: PeerKey | None = None) -> None:
        raise NotImplementedError

    def _snapshot(self) -> tm.Snapshot:
        raise NotImplementedError

    def _build(self, name: str, snap: tm.Snapshot) -> mavlink.MAVLink_message:
        raise NotImplementedError

    def now_s(self) -> float:
        raise NotImplementedError

    def _for_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.config.system_id) and tc in (0, self.config.component_id)

    # ------------------------------------------------------------------ commands
    def _on_command_long(self, msg: Any, peer: PeerKey) -> None:
        if self._for_me(msg):
            self._command(msg, peer, msg.command, (msg.param1, msg.param2, msg.param3,
                                                   msg.param4, msg.param5, msg.param6,
                                                   msg.param7))

    def _on_command_int(self, msg: Any, peer: PeerKey) -> None:
        if self._for_me(msg):
            self._command(msg, peer, msg.command, (msg.param1, msg.param2, msg.param3,
                                                   msg.param4, float(msg.x), float(msg.y),
                                                   msg.z))

    def _command(self, msg: Any, peer: PeerKey, command: int, p: tuple[float, ...]) -> None:
        follow_up: str | None = None
        now = self.now_s()
        if command == cmd.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._streams.set_interval(cmd.as_int(p[0]), p[1], now)
        elif command in (cmd.MAV_CMD_REQUEST_MESSAGE, cmd.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                         cmd.MAV_CMD_GET_HOME_POSITION):
            if command == cmd.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                msg_id = tm.AUTOPILOT_VERSION_ID
            elif command == cmd.MAV_CMD_GET_HOME_POSITION:
                msg_id = tm.STREAM_IDS["HOME_POSITION"]
            else:
                msg_id = cmd.as_int(p[0])
            follow_up = "AUTOPILOT_VERSION" if msg_id == tm.AUTOPILOT_VERSION_ID \
                else tm.STREAM_NAMES.get(msg_id)
            result = ACCEPTED if follow_up else DENIED
        else:
            with self._lock:
                result = cmd.flight_command(self._logic, command, p, now)
        self._send(self._enc.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                msg.get_srcComponent()), peer)
        if follow_up is not None:
            self._send(self._build(follow_up, self._snapshot()), peer)

    def _on_set_mode(self, msg: Any, peer: PeerKey) -> None:
        del peer
        if msg.target_system not in (0, self.config.system_id):
            return
        name = self._logic.rules.mode_name(msg.custom_mode)
        if name is not None:
            with self._lock:
                self._logic.set_mode(name, self.now_s())

    def _on_set_origin(self, msg: Any, peer: PeerKey) -> None:
        """SET_GPS_GLOBAL_ORIGIN (degE7, mm AMSL): an EKF origin reset where allowed; the
        new GPS_GLOBAL_ORIGIN follows on its stream (it changed)."""
        del peer
        if msg.target_system not in (0, self.config.system_id):
            return
        with self._lock:
            moved = self._logic.set_global_origin(msg.latitude / 1e7, msg.longitude / 1e7,
                                                  msg.altitude / 1000.0)
        log.info("SET_GPS_GLOBAL_ORIGIN %s", "taken: local origin moved" if moved
                 else "ignored (origin already set)")

    def _on_timesync(self, msg: Any, peer: PeerKey) -> None:
        if msg.tc1 == 0:
            self._send(self._enc.timesync_encode(int(self.now_s() * 1e9), msg.ts1), peer)

    # ------------------------------------------------------------------ parameters
    def _param_value(self, name: str) -> mavlink.MAVLink_message:
        value, ptype = self.params.encode(name)
        return self._enc.param_value_encode(name.encode(), value, ptype, len(self.params),
                                            self.params.index(name))

    def _on_param_list(self, msg: Any, peer: PeerKey) -> None:
        if self._for_me(msg):
            for name in self.params.names():
                self._send(self._param_value(name), peer)

    def _on_param_read(self, msg: Any, peer: PeerKey) -> None:
        if not self._for_me(msg):
            return
        names = self.params.names()
        name = _param_id(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                return
            name = names[msg.param_index]
        if name in names:
            self._send(self._param_value(name), peer)

    def _on_param_set(self, msg: Any, peer: PeerKey) -> None:
        if not self._for_me(msg):
            return
        name = _param_id(msg.param_id)
        if name not in self.params.names():
            log.warning("PARAM_SET of unknown parameter %r ignored", name)
            return
        try:
            self.params.set(name, self.params.decode(name, msg.param_value, msg.param_type))
        except ValueError as exc:
            self._send(self._enc.statustext_encode(SEV_WARNING, str(exc)[:50].encode()))
            self._send(self._param_value(name), peer)  # the unchanged value: refused
            return
        self._send(self._param_value(name))


def _param_id(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")
