"""The MAVSDK backend's MavlinkDirect feed: the pinned autopilot's messages into the same
entry checks as the pymavlink backend (:class:`~apf_mav.io.mavlink.state.AutopilotView`).

MAVSDK writes a NaN as JSON null, which the checks refuse; messages of another
(sysid, compid) are counted ``foreign`` and dropped. Callbacks run on MAVSDK's threads:
they only hand the fields to the view (which takes its own lock).
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage

from apf_mav.io.mavlink.settings import LinkSettings
from apf_mav.io.mavlink.state import AutopilotView
from apf_mav.io.mavlink.types import LinkStats


class DirectFeed:
    """HEARTBEAT, LOCAL_POSITION_NED, HOME_POSITION, GPS_GLOBAL_ORIGIN and ATTITUDE of the
    pinned autopilot (MavlinkDirect), and the Telemetry plugin's landed state."""

    def __init__(self, settings: LinkSettings, view: AutopilotView, stats: LinkStats,
                 lock: threading.Lock) -> None:
        self.settings = settings
        self._view = view
        self._stats = stats
        self._lock = lock  # guards stats (the backend's lock)

    def subscribe(self, direct: MavlinkDirect) -> None:
        for name, handler in (("HEARTBEAT", self.on_heartbeat),
                              ("LOCAL_POSITION_NED", self.on_position),
                              ("HOME_POSITION", self.on_home),
                              ("GPS_GLOBAL_ORIGIN", self.on_origin),
                              ("ATTITUDE", self.on_attitude)):
            direct.subscribe_message(name, handler)

    def _pinned(self, msg: MavlinkMessage) -> bool:
        ok = (msg.system_id, msg.component_id) == (self.settings.target_sysid,
                                                   self.settings.target_compid)
        with self._lock:
            self._stats.received += 1
            if not ok:
                self._stats.foreign += 1
        return ok

    def _fields(self, msg: MavlinkMessage) -> dict[str, Any] | None:
        try:
            fields = json.loads(msg.fields_json)
        except (TypeError, ValueError):
            fields = None
        if not isinstance(fields, dict):
            with self._lock:
                self._stats.telemetry_invalid += 1
            return None
        return fields

    def on_heartbeat(self, msg: MavlinkMessage, _ud: Any) -> None:
        now = time.monotonic()
        if not self._pinned(msg) or (f := self._fields(msg)) is None:
            return
        self._view.on_heartbeat(f.get("custom_mode"), f.get("base_mode"), f.get("autopilot"),
                                f.get("type"), now)

    def on_position(self, msg: MavlinkMessage, _ud: Any) -> None:
        now = time.monotonic()
        if not self._pinned(msg) or (f := self._fields(msg)) is None:
            return
        self._view.on_local_position(f.get("time_boot_ms"),
                                     (f.get("x"), f.get("y"), f.get("z")),
                                     (f.get("vx"), f.get("vy"), f.get("vz")), now)

    def on_landed(self, landed: Any, _ud: Any) -> None:
        self._view.on_landed(int(landed))

    def on_home(self, msg: MavlinkMessage, _ud: Any) -> None:
        if not self._pinned(msg) or (f := self._fields(msg)) is None:
            return
        self._view.on_home_position(f.get("latitude"), f.get("longitude"), f.get("altitude"),
                                    (f.get("x"), f.get("y"), f.get("z")))

    def on_origin(self, msg: MavlinkMessage, _ud: Any) -> None:
        if not self._pinned(msg) or (f := self._fields(msg)) is None:
            return
        self._view.on_global_origin(f.get("latitude"), f.get("longitude"), f.get("altitude"))

    def on_attitude(self, msg: MavlinkMessage, _ud: Any) -> None:
        if not self._pinned(msg) or (f := self._fields(msg)) is None:
            return
        self._view.on_attitude(f.get("yaw"))
