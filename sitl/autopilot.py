"""The mock autopilot: a MAVLink 2 vehicle that flies like PX4 or ArduPilot.

Usage::

    with MockAutopilot(AutopilotConfig(links=["udpout://127.0.0.1:14540"])) as ap:
        ...  # MAVSDK: Mavsdk(...).add_any_connection("udpin://0.0.0.0:14540")
        ...  # pymavlink: mavutil.mavlink_connection("udpin:127.0.0.1:14540")
        ap.truth().pos_ned_m         # the true state, thread-safe

A client may also talk first to a ``udpin://`` link (pymavlink ``udpout:HOST:PORT``) or
connect to a ``tcpin://`` one (pymavlink ``tcp:HOST:PORT``); ``ap.port(link)`` gives the
port actually bound when the link said port 0.

Threads: a physics/telemetry thread at ``config.rate_hz`` (deadline scheduled, fixed
step; it catches up to 5 missed steps, beyond that it skips and counts an overrun) and
an I/O thread that receives, parses and answers MAVLink. Both use :class:`FlightLogic`
under one lock. :meth:`stop` joins both within ~1 s and closes every socket.

Replies (COMMAND_ACK, PARAM_VALUE of a read, requested messages) go to the sender only;
telemetry, STATUSTEXT and PARAM_VALUE after a PARAM_SET go to every peer of every link.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from types import TracebackType

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl import telemetry as tm
from sitl.autopilot_config import AutopilotConfig
from sitl.autopilot_handlers import HandlersMixin
from sitl.dynamics import VehicleState
from sitl.faults import DelayLine, FaultInjector
from sitl.flight import FlightLogic, Truth
from sitl.mavlink_endpoint import LinkHub, PeerKey
from sitl.params import ParamStore
from sitl.streams import StreamSchedule

__all__ = ["MockAutopilot", "Truth"]

log = logging.getLogger(__name__)

MAX_CATCH_UP_STEPS = 5
SIGNING_EPOCH_S = 1_420_070_400  # 2015-01-01, MAVLink 2 signing timestamps (10 us units)
JOIN_TIMEOUT_S = 2.0


class _Sink:
    """File object for the encoder: the autopilot packs messages itself."""

    def write(self, data: bytes) -> None:  # pragma: no cover - never called
        del data


class MockAutopilot(HandlersMixin):
    """A simulated PX4 or ArduPilot vehicle on real UDP/TCP sockets.

    Parameters
    ----------
    config
        Dialect, vehicle, links, parameters, dynamics, faults.
    initial_position_ned
        Start position (m, local NED around home); default the origin, on the ground. A
        multicopter started above the ground (z < 0) starts armed and holding there in
        LOITER (PX4 AUTO_LOITER, ArduCopter LOITER); a rover is put on the ground.
    seed
        Seeds wind gusts and fault injection (with ``config.faults.seed``).
    initial_yaw_rad
        The heading at start (rad from north, clockwise).
    """

    def __init__(self, config: AutopilotConfig, *,
                 initial_position_ned: object | None = None, seed: int = 0,
                 initial_yaw_rad: float = 0.0) -> None:
        self.config = config
        self.seed = seed
        self.params = ParamStore(config.dialect, config.vehicle, config.params)
        start = VehicleState.at_rest((0.0, 0.0, 0.0) if initial_position_ned is None
                                     else initial_position_ned, float(initial_yaw_rad))
        self._logic = FlightLogic(config, self.params, start, seed=seed)
        self._lock = threading.Lock()
        self._tx_lock = threading.Lock()
        self._enc = mavlink.MAVLink(_Sink(), config.system_id, config.component_id)
        self._unsigned_ok: frozenset[int] = frozenset()
        if config.signing is not None:
            sg = config.signing
            self._enc.signing.secret_key = sg.key
            self._enc.signing.sign_outgoing = True
            self._enc.signing.link_id = sg.link_id
            self._enc.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
            self._unsigned_ok = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}")
                                          for n in sg.accept_unsigned)
        self._parsers: dict[PeerKey, mavlink.MAVLink] = {}
        fseed = (seed * 1_000_003 + config.faults.seed) & 0xFFFFFFFF
        self._fault_in = FaultInjector(config.faults.for_inbound(), fseed)
        self._fault_out = FaultInjector(config.faults.for_outbound(), fseed + 1)
        self._delayed_in: DelayLine[tuple[PeerKey, bytes]] = DelayLine()
        self._delayed_out: DelayLine[tuple[PeerKey | None, bytes]] = DelayLine()
        self._streams = StreamSchedule(config.initial_stream_rates_hz(), config.rate_hz)
        self._sent_version: dict[str, int] = {}  # on-change streams: the frame last sent
        self._hub: LinkHub | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._t0 = time.monotonic()
        self._now_s = 0.0
        self.overruns = 0
        self.error: str | None = None
        self._handlers: dict[str, Callable[[mavlink.MAVLink_message, PeerKey], None]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "TIMESYNC": self._on_timesync,
            "SET_GPS_GLOBAL_ORIGIN": self._on_set_origin,
        }

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> MockAutopilot:
        """Open the links and start the threads (returns self)."""
        if self._threads:
            raise RuntimeError("MockAutopilot already started")
        self._hub = LinkHub(list(self.config.links))
        self._t0 = time.monotonic()
        self._stop.clear()
        self._threads = [threading.Thread(target=self._guarded, args=(self._physics_loop,),
                                          name="ap-physics", daemon=True),
                         threading.Thread(target=self._guarded, args=(self._io_loop,),
                                          name="ap-io", daemon=True)]
        for t in self._threads:
            t.start()
        log.info("mock autopilot %s %s up, links %s", self.config.dialect,
                 self.config.vehicle, self.bound_ports)
        return self

    def stop(self) -> None:
        """Stop the threads (joined, bounded time) and close the sockets. Idempotent."""
        self._stop.set()
        for t in self._threads:
            t.join(JOIN_TIMEOUT_S)
            if t.is_alive():
                log.error("thread %s did not stop within %.1f s", t.name, JOIN_TIMEOUT_S)
        self._threads = []
        if self._hub is not None:
            self._hub.close()
            self._hub = None

    def __enter__(self) -> MockAutopilot:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _guarded(self, loop: Callable[[], None]) -> None:
        """Run a thread's loop; a crash is logged, stops the autopilot, and is kept in
        :attr:`error` (the vehicle must not silently freeze)."""
        try:
            loop()
        except Exception as exc:
            log.exception("mock autopilot thread %s failed", threading.current_thread().name)
            self.error = f"{threading.current_thread().name}: {exc!r}"
            self._stop.set()

    @property
    def running(self) -> bool:
        """True while both threads run (False after stop() or a crash, see ``error``)."""
        return bool(self._threads) and all(t.is_alive() for t in self._threads)

    # ------------------------------------------------------------------ queries
    @property
    def bound_ports(self) -> dict[str, int]:
        """Link string -> local port bound (for udpout links: the source port)."""
        return {} if self._hub is None else self._hub.bound_ports()

    def port(self, link: str) -> int:
        """The port bound for ``link`` (one of ``config.links``)."""
        return self.bound_ports[link]

    def truth(self) -> Truth:
        """True state (time since start, NED position/velocity/acceleration, mode...)."""
        with self._lock:
            return self._logic.truth(self._now_s)

    def failsafe_events(self) -> list[tuple[float, str, str]]:
        """(time_s, kind, mode after) of every failsafe that fired."""
        with self._lock:
            return list(self._logic.failsafe_events)

    def stats(self) -> dict[str, object]:
        """Setpoints accepted/rejected (and the last reason), setpoints carrying NaN in a
        used field, physics overruns, thread error: for tests of a client's behaviour."""
        with self._lock:
            lg = self._logic
            return {"setpoints_accepted": lg.setpoints_accepted,
                    "setpoints_rejected": lg.setpoints_rejected,
                    "setpoints_with_nan": lg.setpoints_with_nan,
                    "last_reject_reason": lg.last_reject_reason,
                    "overruns": self.overruns, "error": self.error}

    def fault_counters(self) -> dict[str, dict[str, int]]:
        return {"inbound": vars(self._fault_in.counters).copy(),
                "outbound": vars(self._fault_out.counters).copy()}

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    # ------------------------------------------------------------------ physics
    def _physics_loop(self) -> None:
        dt = 1.0 / self.config.rate_hz
        ticks = 0
        while not self._stop.is_set():
            due = int(self.now_s() / dt)
            steps = due - ticks
            if steps > MAX_CATCH_UP_STEPS:
                self.overruns += 1
                ticks = due - MAX_CATCH_UP_STEPS
                steps = MAX_CATCH_UP_STEPS
            for _ in range(max(steps, 0)):
                ticks += 1
                with self._lock:
                    self._now_s = ticks * dt
                    self._logic.step(dt, self._now_s)
            self._flush_statustext()
            self._send_streams()
            self._stop.wait(max(0.0, (ticks + 1) * dt - self.now_s()))

    def _snapshot(self) -> tm.Snapshot:
        with self._lock:
            lg = self._logic
            s = lg.state
            return tm.Snapshot(self._now_s, lg.rules.autopilot_id, lg.vehicle, lg.mode,
                               lg.custom_mode, lg.behaviour, lg.rules.manual_input(lg.mode),
                               lg.armed, lg.landed_state(), s.pos_ned_m.copy(),
                               s.vel_ned_m_s.copy(), s.acc_ned_m_s2.copy(), s.yaw_rad,
                               **tm.geo_fields(lg.geo))  # type: ignore[arg-type]

    def _send_streams(self) -> None:
        due = self._streams.due(self.now_s())
        if due:
            snap = self._snapshot()
            on_change = self._logic.rules.on_change_streams
            for name in due:
                if name in on_change:  # only when changed since it was last sent
                    if self._sent_version.get(name) == snap.geo_version:
                        continue
                    self._sent_version[name] = snap.geo_version
                self._send(self._build(name, snap))

    def _build(self, name: str, snap: tm.Snapshot) -> mavlink.MAVLink_message:
        enc = self._enc
        if name == "HOME_POSITION":
            return tm.home_position(snap, enc, self._logic.rules.home_local_xyz)
        if name == "GPS_GLOBAL_ORIGIN":
            return tm.gps_global_origin(snap, enc)
        if name == "GLOBAL_POSITION_INT":
            return tm.global_position_int(snap, enc)
        if name == "AUTOPILOT_VERSION":
            return tm.autopilot_version(self._logic.rules, self.config.system_id, self.seed,
                                        enc)
        builder = {"HEARTBEAT": tm.heartbeat, "SYS_STATUS": tm.sys_status,
                   "SYSTEM_TIME": tm.system_time, "EXTENDED_SYS_STATE": tm.extended_sys_state,
                   "LOCAL_POSITION_NED": tm.local_position_ned,
                   "ATTITUDE": tm.attitude}[name]
        return builder(snap, enc)

    def _flush_statustext(self) -> None:
        with self._lock:
            texts, self._logic.statustexts = self._logic.statustexts, []
        for severity, text in texts:
            log.info("STATUSTEXT %s", text)
            self._send(self._enc.statustext_encode(severity, text.encode()))

    # ------------------------------------------------------------------ sending
    def _send(self, msg: mavlink.MAVLink_message, to: PeerKey | None = None) -> None:
        hub = self._hub
        with self._tx_lock:
            buf = msg.pack(self._enc)
            self._enc.seq = (self._enc.seq + 1) % 256
            if hub is not None and not self._fault_out.active:
                # sent in the order packed: a signed packet's timestamp must be newer than
                # the last one the receiver took (MAVLink 2 replay protection), so two
                # threads may not swap theirs between the signing and the socket
                hub.send(buf, to)
                return
        if hub is None:
            return
        now = self.now_s()
        for when in self._fault_out.deliveries(now):
            if when <= now:
                hub.send(buf, to)
            else:
                self._delayed_out.push(when, (to, buf))

    # ------------------------------------------------------------------ receiving
    def _io_loop(self) -> None:
        while not self._stop.is_set():
            hub = self._hub
            if hub is None:
                return
            timeout = 0.05
            if self._fault_in.active or self._fault_out.active:
                timeout = 0.002
            for peer, data in hub.poll(timeout):
                self._receive(peer, data)
            now = self.now_s()
            for peer, data in self._delayed_in.pop_due(now):
                self._parse(peer, data)
            for to, buf in self._delayed_out.pop_due(now):
                hub.send(buf, to)

    def _receive(self, peer: PeerKey, data: bytes) -> None:
        if not self._fault_in.active:
            self._parse(peer, data)
            return
        now = self.now_s()
        for when in self._fault_in.deliveries(now):
            if when <= now:
                self._parse(peer, data)
            else:
                self._delayed_in.push(when, (peer, data))

    def _parse(self, peer: PeerKey, data: bytes) -> None:
        parser = self._parsers.get(peer)
        if parser is None:
            parser = mavlink.MAVLink(_Sink(), self.config.system_id, self.config.component_id)
            parser.robust_parsing = True
            if self.config.signing is not None:
                parser.signing.secret_key = self.config.signing.key
                parser.signing.allow_unsigned_callback = self._allow_unsigned
            self._parsers[peer] = parser
        try:
            msgs = parser.parse_buffer(data) or []
        except mavlink.MAVError as exc:
            log.debug("unparseable packet from %s: %s", peer, exc)
            return
        for msg in msgs:
            handler = self._handlers.get(msg.get_type())
            if handler is None:
                continue
            try:
                handler(msg, peer)
            except ValueError as exc:
                log.warning("%s from %s refused: %s", msg.get_type(), peer, exc)
            self._flush_statustext()

    def _allow_unsigned(self, mav: mavlink.MAVLink, msg_id: int) -> bool:
        del mav
        return msg_id in self._unsigned_ok

    def signing_counters(self) -> dict[str, int]:
        """Signed packets accepted, unsigned accepted (allowed list), rejected; all peers."""
        out = {"good": 0, "unsigned_accepted": 0, "rejected": 0}
        for parser in list(self._parsers.values()):
            out["good"] += parser.signing.goodsig_count
            out["unsigned_accepted"] += parser.signing.unsigned_count
            out["rejected"] += parser.signing.reject_count
        return out

    # ------------------------------------------------------------------ setpoints
    def _on_position_target(self, msg: mavlink.MAVLink_message, peer: PeerKey) -> None:
        del peer
        if not self._for_me(msg):
            return
        pos = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
        acc = np.array([msg.afx, msg.afy, msg.afz], dtype=np.float64)
        with self._lock:
            why = self._logic.position_target(msg.type_mask, msg.coordinate_frame, pos, vel,
                                              acc, msg.yaw, self.now_s(), msg.yaw_rate)
        if why is not None:
            log.debug("setpoint dropped: %s", why)


