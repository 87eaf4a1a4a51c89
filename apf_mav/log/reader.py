"""Reading a flight log back: its records, its ticks, and the tick's exact inputs.

One pass through the file in order (``mcap``'s stream reader), so a file that was cut
short (power loss, SIGKILL) reads up to its last complete chunk (``Segment.complete`` is
then False). :func:`logged_ticks` groups the messages by tick; :func:`tick_inputs`
rebuilds the very :class:`~apf_mav.companion.tick.TickInputs` the tick read, and
:func:`logged_sent` what it sent (:class:`~apf_mav.companion.record.Sent`). A file that
is not a flight log, or whose contents do not decode, is a :class:`LogFormatError` naming
the file and the tick, never a traceback.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import json
import math
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from apf_mav.companion.clock import ClockReading
from apf_mav.companion.config import CompanionConfig, ConfigError, config_from_dict
from apf_mav.companion.engagement import Action
from apf_mav.companion.loop import TickInfo
from apf_mav.companion.record import Sent
from apf_mav.companion.sources import Drained, Received
from apf_mav.companion.tick import SetpointOut, TickInputs
from apf_mav.io.mavlink import Telemetry
from apf_mav.log import schemas as S

# what a damaged or cut-short file raises inside the stream reader
_READ_ERRORS = (McapError, EOFError, struct.error, zlib.error, ValueError, OSError)


class LogFormatError(ValueError):
    """A file that is not a flight log, or a message that does not decode."""


@dataclass(slots=True)
class Segment:
    """One file's records: its start and end metadata and whether it ended in order."""

    path: Path
    start: dict[str, str] = field(default_factory=dict)
    end: dict[str, str] | None = None
    complete: bool = False
    error: str | None = None  # why reading stopped early (None: it did not)

    @property
    def segment(self) -> int:
        return int(self.start.get("segment", "0"))

    @property
    def first_tick(self) -> int:
        return int(self.start.get("first_tick", "0"))


@dataclass(frozen=True, slots=True)
class LoggedTick:
    """One tick's messages: ``one[topic]`` for the channels written once a tick,
    ``many[topic]`` for the events and state changes."""

    index: int
    log_time_ns: int
    one: dict[str, dict[str, Any]]
    many: dict[str, list[dict[str, Any]]]


def read_records(path: Path, seg: Segment) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """``(topic, log_time_ns, message)`` in file order; fills ``seg`` as it goes."""
    topics: dict[int, str] = {}
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        records = StreamReader(fh, record_size_limit=1 << 28).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                break
            except _READ_ERRORS as exc:
                if not seg.start:
                    raise LogFormatError(f"{path}: not an MCAP flight log ({exc})") from None
                seg.error = f"the file ends early ({type(exc).__name__}: {exc})"
                break
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Metadata):
                if rec.name == S.META_START:
                    seg.start = dict(rec.metadata)
                elif rec.name == S.META_END:
                    seg.end = dict(rec.metadata)
            elif isinstance(rec, Message):
                if not seg.start:
                    raise LogFormatError(f"{path}: not an apf-mav flight log (no "
                                         f"'{S.META_START}' record before the messages)")
                try:
                    data = json.loads(rec.data)
                except ValueError as exc:
                    raise LogFormatError(f"{path}: a message is not JSON ({exc})") from None
                yield topics.get(rec.channel_id, "?"), rec.log_time, data
            elif isinstance(rec, Footer):
                seg.complete = True
            elif isinstance(rec, Schema):
                continue
    finally:
        fh.close()
    if not seg.start:
        raise LogFormatError(f"{path}: not an apf-mav flight log (no '{S.META_START}' "
                             "record)")
    if seg.start.get("schema") != S.LOG_SCHEMA:
        raise LogFormatError(f"{path}: log schema {seg.start.get('schema')!r}, this apf-mav "
                             f"reads {S.LOG_SCHEMA!r}")


_MANY = (S.TOPIC_EVENTS, S.TOPIC_STATE)


def logged_ticks(path: Path, seg: Segment) -> Iterator[LoggedTick]:
    """The file's ticks in order (the writer writes a tick's messages together)."""
    current: LoggedTick | None = None
    for topic, t, msg in read_records(path, seg):
        k = msg.get("index") if topic == S.TOPIC_TICK else msg.get("tick")
        if topic in (S.TOPIC_TF, S.TOPIC_SCENE, S.TOPIC_ROBOT, S.TOPIC_GOAL, S.TOPIC_EVENTS):
            k = current.index if current is not None else None  # these carry no tick
        if topic == S.TOPIC_TICK:
            if current is not None:
                yield current
            if not isinstance(k, int):
                raise LogFormatError(f"{path}: a {S.TOPIC_TICK} message without an index")
            current = LoggedTick(k, t, {}, {})
        if current is None or k != current.index:
            raise LogFormatError(f"{path}: a {topic} message of tick {k} outside its tick")
        if topic in _MANY:
            current.many.setdefault(topic, []).append(msg)
        else:
            current.one[topic] = msg
    # a file cut short may end inside a tick: the last one counts once its estimates
    # (written after everything the replay reads) are in
    if current is not None and (seg.complete or S.TOPIC_ESTIMATES in current.one):
        yield current


# ------------------------------------------------------------------ exact decoding
def _float(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise TypeError(f"expected a number, got {v!r}")
    x = float(v)
    if isinstance(v, str) and math.isfinite(x):
        raise TypeError(f"expected a number, got the string {v!r}")
    return x


def _vec3(d: Any) -> np.ndarray:
    return np.array([_float(d["x"]), _float(d["y"]), _float(d["z"])], dtype=np.float64)


def _payload(d: dict[str, Any]) -> bytes:
    if "text" in d:
        return str(d["text"]).encode("utf-8")
    return base64.b64decode(d["base64"], validate=True)


def _received(msg: dict[str, Any] | None) -> tuple[Received, ...]:
    if msg is None:
        return ()
    return tuple((str(s["key"]), _payload(s), _float(s["recv_wall_s"]))
                 for s in msg["samples"])


def _telemetry(d: dict[str, Any]) -> Telemetry:
    values: dict[str, Any] = {}
    for f in dataclasses.fields(Telemetry):
        v = d.get(f.name)
        kind = str(f.type)
        if isinstance(v, dict):
            values[f.name] = _vec3(v)
        elif v is None:
            values[f.name] = None
        elif kind.startswith("float"):
            values[f.name] = _float(v)
        else:
            values[f.name] = v
    return Telemetry(**values)


def tick_inputs(path: Path, t: LoggedTick) -> TickInputs:
    """The inputs tick ``t.index`` read, exactly."""
    try:
        m = t.one[S.TOPIC_TICK]
        info = TickInfo(int(m["index"]), _float(m["deadline_s"]), _float(m["started_s"]),
                        int(m["skipped"]), int(m["overruns_total"]), int(m["skipped_total"]),
                        early=bool(m.get("early", False)))  # logs before 'early' had none
        tracks = _received(t.one.get(S.TOPIC_TRACKS_IN))
        commands = _received(t.one.get(S.TOPIC_COMMANDS_IN))
        if (len(tracks), len(commands)) != (m["tracks_in"], m["commands_in"]):
            raise ValueError(f"{m['tracks_in']} track and {m['commands_in']} command "
                             f"samples were drained, {len(tracks)} and {len(commands)} logged")
        tel = t.one.get(S.TOPIC_TELEMETRY)
        if bool(m["telemetry"]) != (tel is not None):
            raise ValueError("the telemetry snapshot is missing")
        return TickInputs(info=info, clock=ClockReading(_float(m["mono_s"]), _float(m["wall_s"])),
                          drained=Drained(tracks, commands),
                          telemetry=None if tel is None else _telemetry(tel),
                          autopilot_alive=bool(m["autopilot_alive"]),
                          shutdown=bool(m["shutdown"]))
    except (KeyError, TypeError, ValueError, binascii.Error) as exc:
        raise LogFormatError(f"{path}: tick {t.index}: the logged inputs do not decode "
                             f"({type(exc).__name__}: {exc})") from None


def _action(d: dict[str, Any]) -> Action:
    alt = d.get("altitude_m")
    return Action(d["kind"], d.get("mode"), None if alt is None else _float(alt))


def logged_sent(path: Path, t: LoggedTick) -> Sent:
    """What tick ``t.index`` sent, as logged."""
    try:
        d = t.one[S.TOPIC_DECISION]
        sp = t.one.get(S.TOPIC_SETPOINT)
        setpoint = None if sp is None else SetpointOut(
            _vec3(sp["vel_ned_m_s"]),
            None if sp["acc_ned_m_s2"] is None else _vec3(sp["acc_ned_m_s2"]))
        return Sent(t.index, str(d["state"]), tuple(_action(a) for a in d["actions"]),
                    setpoint, bool(d["stop_setpoints"]), d["heartbeat_ok"])
    except (KeyError, TypeError, ValueError) as exc:
        raise LogFormatError(f"{path}: tick {t.index}: the logged decision does not decode "
                             f"({type(exc).__name__}: {exc})") from None


def logged_config(path: Path, seg: Segment) -> CompanionConfig:
    """The config the run's tick ran with (from the file's start record)."""
    try:
        raw = json.loads(seg.start["config"])
        return config_from_dict(raw, f"{path} (the logged config)", env={})
    except KeyError:
        raise LogFormatError(f"{path}: the start record has no config") from None
    except ValueError as exc:  # not JSON, or a ConfigError
        what = str(exc) if isinstance(exc, ConfigError) else f"not JSON ({exc})"
        raise LogFormatError(f"{path}: the logged config cannot be used: {what}") from None
