"""MAVSDK plumbing for the MAVSDK backend: commands as futures, MAVSDK's log lines.

Commands: MAVSDK's blocking calls on a small pool, as futures.
Every future resolves to a :class:`CommandResult` and never raises: a MAVSDK error or a
timeout becomes a result with ``result=None`` (or the MAV_RESULT MAVSDK's result enum
stands for). MAVSDK retries by itself (0.5 s timeout, 3 retries).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from mavsdk import LogLevel, MavsdkError, log_subscribe
from mavsdk.plugins.action import ActionError, ActionResult
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.offboard import OffboardError, OffboardResult

from apf_mav.io.mavlink.protocol import MavResult
from apf_mav.io.mavlink.settings import LinkSettings
from apf_mav.io.mavlink.types import CommandResult, LinkError, LinkStats

_mavsdk_log = logging.getLogger("mavsdk")
_log_routed = False
_log_lock = threading.Lock()

Outcome = tuple[int | None, str]  # (MAV_RESULT or None for no final ACK, detail)

_R = MavResult
_ACTION_RESULTS: dict[ActionResult, int | None] = {
    ActionResult.SUCCESS: _R.ACCEPTED, ActionResult.BUSY: _R.TEMPORARILY_REJECTED,
    ActionResult.COMMAND_DENIED: _R.DENIED,
    ActionResult.COMMAND_DENIED_LANDED_STATE_UNKNOWN: _R.DENIED,
    ActionResult.COMMAND_DENIED_NOT_LANDED: _R.DENIED,
    ActionResult.UNSUPPORTED: _R.UNSUPPORTED, ActionResult.TIMEOUT: None,
    ActionResult.NO_SYSTEM: None, ActionResult.CONNECTION_ERROR: None,
}
_OFFBOARD_RESULTS: dict[OffboardResult, int | None] = {
    OffboardResult.SUCCESS: _R.ACCEPTED, OffboardResult.BUSY: _R.TEMPORARILY_REJECTED,
    OffboardResult.COMMAND_DENIED: _R.DENIED, OffboardResult.NO_SETPOINT_SET: _R.DENIED,
    OffboardResult.TIMEOUT: None, OffboardResult.NO_SYSTEM: None,
    OffboardResult.CONNECTION_ERROR: None,
}


def call(method: Callable[[], Any]) -> Outcome:
    """Run a MAVSDK Action/Offboard blocking call; its result as a MAV_RESULT."""
    try:
        method()
    except ActionError as e:
        return _ACTION_RESULTS.get(e.result, _R.FAILED), e.result.name
    except OffboardError as e:
        return _OFFBOARD_RESULTS.get(e.result, _R.FAILED), e.result.name
    return _R.ACCEPTED, ""


def command_long(settings: LinkSettings, command: int,
                 params: tuple[float, ...]) -> MavlinkMessage:
    """A COMMAND_LONG to the pinned autopilot as a MavlinkDirect message."""
    full = list(params) + [0.0] * (7 - len(params))
    fields = {"target_system": settings.target_sysid,
              "target_component": settings.target_compid, "command": command,
              "confirmation": 0,
              # libmav reads JSON null as NaN (PX4's "unset"); NaN is not JSON, and the
              # string "nan" would silently become 0.0 (lat/lon 0!)
              **{f"param{i + 1}": full[i] if math.isfinite(full[i]) else None
                 for i in range(7)}}
    return MavlinkMessage("COMMAND_LONG", settings.own_sysid, settings.resolved_own_compid,
                          settings.target_sysid, settings.target_compid, json.dumps(fields))


def direct_command(direct: MavlinkDirect, settings: LinkSettings, command: int,
                   params: tuple[float, ...]) -> Outcome:
    """COMMAND_LONG through MavlinkDirect (MAVSDK matches the ACK and retries)."""
    try:
        ack = direct.send_command(command_long(settings, command, params))
    except MavlinkDirectError as e:
        return None, e.result.name
    try:
        result = json.loads(ack.fields_json).get("result")
    except (TypeError, ValueError, AttributeError):
        result = None
    return (int(result), "") if isinstance(result, int) else (None, "unreadable ACK")


class CommandPool:
    """A 2-thread pool running blocking MAVSDK calls; ``lock`` guards ``stats``."""

    def __init__(self, stats: LinkStats, lock: threading.Lock) -> None:
        self._stats = stats
        self._lock = lock
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="mavsdk-cmd")
        self._outstanding: dict[Future[CommandResult], int] = {}

    def submit(self, command: int, fn: Callable[[], Outcome]) -> Future[CommandResult]:
        fut: Future[CommandResult] = Future()
        started = time.monotonic()
        with self._lock:
            self._stats.commands_sent += 1
            self._outstanding[fut] = command

        def task() -> None:
            try:
                result, detail = fn()
            except (MavsdkError, LinkError, RuntimeError) as e:  # a result, never a raise
                result, detail = None, f"{type(e).__name__}: {e}"
            with self._lock:
                if result is None:
                    self._stats.command_timeouts += 1
                self._outstanding.pop(fut, None)
            if not fut.done():
                fut.set_result(CommandResult(command, result, 1, time.monotonic() - started,
                                             detail))

        self._pool.submit(task)
        return fut

    def close(self) -> None:
        """Wait for the calls in flight (bounded by MAVSDK's own timeouts), resolve the
        rest as "link closed"."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        with self._lock:
            outstanding = list(self._outstanding.items())
        for fut, command in outstanding:
            if not fut.done():
                fut.set_result(CommandResult(command, None, 0, 0.0, "link closed"))


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (logger ``mavsdk``), once."""
    global _log_routed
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
