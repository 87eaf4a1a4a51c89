"""The flight log's writer: a :class:`~apf_mav.companion.record.Recorder` that writes MCAP.

The tick only hands its (inputs, outputs) to :meth:`FlightLog.record`, which puts them
on a bounded queue and returns (about a microsecond; a full queue drops the tick and
counts it, it never waits). A writer thread turns each tick into its JSON messages
(:mod:`.encode`), writes them into the current file (zstd chunks), flushes and syncs the
file every ``flush_s``, begins the next segment before the file would pass
``max_file_mb``, and keeps the folder within its bounds (:mod:`.files`). Any error of
the disk (full, gone, read-only) or of the encoder disables the log with one error line;
the vehicle keeps flying, the loop never sees it.

Each file is a complete MCAP file with a start record (metadata ``apf-mav``: the run id,
the segment, the config the tick ran with) and, when closed in order, an end record
(``apf-mav.end``: the ticks in it, how many were dropped, why it was closed).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, IndexType, Writer

from apf_mav import __version__
from apf_mav.companion.clock import SYSTEM_CLOCK, Clock
from apf_mav.companion.config import CompanionConfig
from apf_mav.companion.sections import LogSection
from apf_mav.companion.tick import TickInputs, TickOutputs
from apf_mav.log import files, schemas
from apf_mav.log.common import log_time_ns
from apf_mav.log.encode import Encoder, dumps, tick_config

log = logging.getLogger(__name__)

_STOP = object()
_MAX_QUEUED_BYTES = 1 << 20  # drained payload bytes held by the queued ticks, at most


def _payload_bytes(inputs: TickInputs) -> int:
    d = inputs.drained
    return sum(len(p) for _, p, _ in d.tracks) + sum(len(p) for _, p, _ in d.commands)

_CLOSE_WAIT_S = 0.4  # the daemon exits within 2 s of SIGTERM: never wait longer on a disk
_CHUNK_INDEX_BYTES = 128  # one chunk's index record in the summary (no message indexes)
_RECORD_BYTES = 32  # a message record's header in a chunk
# the summary repeats every schema and channel record
_SCHEMA_BYTES = sum(len(json.dumps(c.schema)) + 2 * len(c.topic) + 96 for c in schemas.CHANNELS)


@dataclass(frozen=True, slots=True)
class LogStats:
    """Counters since the log opened: ticks written and dropped (queue full), files
    begun, bytes written, and why it stopped (None while it runs)."""

    written: int
    dropped: int
    files: int
    bytes: int
    disabled: str | None
    current: Path | None


class _Segment:
    """One open MCAP file."""

    def __init__(self, path: Path, chunk_size: int) -> None:
        self.path = path
        self.stream: IO[bytes] = open(path, "xb")
        try:
            self.writer = Writer(self.stream, chunk_size=chunk_size,
                                 compression=CompressionType.ZSTD,
                                 index_types=IndexType.CHUNK | IndexType.METADATA)
            self.writer.start(profile="", library=f"apf-mav {__version__}")
            self.channels: dict[str, int] = {}
            for ch in schemas.CHANNELS:
                sid = self.writer.register_schema(ch.schema_name, "jsonschema",
                                                  json.dumps(ch.schema).encode())
                self.channels[ch.topic] = self.writer.register_channel(ch.topic, "json", sid)
        except BaseException:
            self.stream.close()
            raise
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.ticks = 0
        self.flushes = 0
        self.raw_bytes = 0  # uncompressed message bytes added

    def size(self) -> int:
        return self.stream.tell()

    def finish(self, end: dict[str, str]) -> None:
        self.writer.add_metadata(schemas.META_END, end)
        self.writer.finish()
        self.stream.flush()
        os.fsync(self.stream.fileno())
        self.stream.close()

    def abandon(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self.stream.close()


class FlightLog:
    """The flight log of one run (see the module docstring).

    Parameters
    ----------
    cfg : CompanionConfig
        The daemon's config (its ``[log]`` section, and what a replay needs of it).
    clock : Clock
        Names the run's files by its wall time (the system clock by default).
    settings : LogSection, optional
        Instead of ``cfg.log``.
    """

    def __init__(self, cfg: CompanionConfig, *, clock: Clock = SYSTEM_CLOCK,
                 settings: LogSection | None = None) -> None:
        self.settings = s = settings or cfg.log
        self._disabled: str | None = None
        try:
            self.folder = s.resolved_dir()
        except (RuntimeError, KeyError, OSError) as exc:  # no home directory to default to
            self.folder = Path("flightlogs")
            self._disabled = f"no log directory: {exc} (set [log] dir)"
        self.vehicle = cfg.vehicle.name
        self.run_id = uuid.uuid4().hex
        self.start_wall_s = clock.wall()
        self.bounds = files.Bounds(round(s.max_file_mb * files.MB), s.max_files,
                                   round(s.max_total_mb * files.MB),
                                   round(s.min_free_mb * files.MB))
        self._chunk_size = max(4096, min(1 << 20, self.bounds.max_file_bytes // 16))
        self._config_json = json.dumps(tick_config(cfg), separators=(",", ":"))
        self._encoder = Encoder(cfg, scene_hz=s.scene_hz)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=s.queue_ticks)
        self._queued_bytes = 0  # drained payload bytes the queued ticks hold
        self._segment: _Segment | None = None
        self._segments = 0
        self._written = 0
        self._dropped = 0
        self._bytes_closed = 0
        self._largest = 0  # the largest tick's bytes (uncompressed): the rotation margin
        self._closed = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="flightlog", daemon=True)
        if self._disabled is not None:
            log.error("flight log disabled: %s; the vehicle keeps flying", self._disabled)
            return
        self._thread.start()
        log.info("flight log: %s/%s", self.folder,
                 files.segment_name(self.vehicle, self.start_wall_s, self.run_id, 0))

    # ------------------------------------------------------------------ tick thread
    def record(self, inputs: TickInputs, outputs: TickOutputs) -> None:
        """Queue one tick (never blocks, never raises)."""
        if self._disabled is not None or self._closed:
            return
        size = _payload_bytes(inputs)
        try:
            # bounded in bytes as well as ticks: a flood's samples are held by the queued
            # ticks, and a writer behind must not make the daemon's memory grow (issue 12
            # item 7)
            if self._queued_bytes + size > _MAX_QUEUED_BYTES:
                raise queue.Full
            self._queue.put_nowait((inputs, outputs, size))
            with self._lock:
                self._queued_bytes += size
        except queue.Full:
            self._dropped += 1
            if self._dropped == 1 or self._dropped % 1000 == 0:
                log.warning("flight log: the writer is behind, %d tick(s) dropped so far "
                            "(a replay stops at the first)", self._dropped)

    @property
    def stats(self) -> LogStats:
        with self._lock:
            seg = self._segment
            current = 0 if seg is None else seg.size()
            return LogStats(self._written, self._dropped, self._segments,
                            self._bytes_closed + current, self._disabled,
                            None if seg is None else seg.path)

    def close(self, timeout_s: float = _CLOSE_WAIT_S) -> LogStats:
        """Write what is queued, finish the file and stop the thread; waits at most
        ``timeout_s`` (a hung disk leaves the file cut short, still readable)."""
        deadline = time.monotonic() + timeout_s
        self._closed = True
        if self._thread.is_alive():
            with contextlib.suppress(queue.Full):
                self._queue.put(_STOP, timeout=max(0.0, deadline - time.monotonic()))
            self._thread.join(max(0.0, deadline - time.monotonic()))
            if self._thread.is_alive():
                log.warning("flight log: the writer did not finish within %.1f s; the last "
                            "file may end early", timeout_s)
        return self.stats

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ writer thread
    def _run(self) -> None:
        next_flush = time.monotonic() + self.settings.flush_s
        try:
            while True:
                try:
                    item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
                except queue.Empty:
                    item = None
                if item is _STOP:
                    self._finish("closed")
                    return
                if item is not None:
                    inp, out, size = item
                    with self._lock:
                        self._queued_bytes -= size
                    self._write(inp, out)
                if time.monotonic() >= next_flush:
                    self._flush()
                    next_flush = time.monotonic() + self.settings.flush_s
        except Exception as exc:
            self._fail(exc)

    def _write(self, inp: TickInputs, out: TickOutputs) -> None:
        msgs = self._encoder.encode(inp, out)
        seg = self._segment or self._open(inp.info.index)
        t = log_time_ns(inp.clock.wall_s)
        size = 0
        for topic, data in msgs:
            payload = dumps(data)
            size += len(payload)
            seg.writer.add_message(seg.channels[topic], log_time=t, data=payload,
                                   publish_time=t)
        k = inp.info.index
        seg.first_tick = k if seg.first_tick is None else seg.first_tick
        seg.last_tick = k
        seg.ticks += 1
        with self._lock:
            self._written += 1
        self._largest = max(self._largest, size)
        seg.raw_bytes += size + _RECORD_BYTES * len(msgs)
        if seg.size() + self._margin(seg) > self.bounds.max_file_bytes:
            self._finish("rotated")  # the next tick opens the next segment

    def _margin(self, seg: _Segment) -> int:
        """What the file can still grow by before it is finished: the chunk being built
        (at most chunk_size plus the tick that closes it, zstd never grows it by more
        than a little), the end record and the summary (schemas and channels again, one
        index per chunk)."""
        chunks = seg.flushes + seg.raw_bytes // self._chunk_size + 1
        chunk = self._chunk_size + self._largest
        return (chunk + chunk // 64 + 512 + _SCHEMA_BYTES + _CHUNK_INDEX_BYTES * chunks
                + 2048)

    def _open(self, first_tick: int) -> _Segment:
        self.folder.mkdir(parents=True, exist_ok=True)
        files.make_room(self.folder, self.bounds)
        self._check_free()
        path = self.folder / files.segment_name(self.vehicle, self.start_wall_s, self.run_id,
                                                self._segments)
        seg = _Segment(path, self._chunk_size)
        seg.writer.add_metadata(schemas.META_START, {
            "schema": schemas.LOG_SCHEMA, "run_id": self.run_id,
            "segment": str(self._segments), "vehicle": self.vehicle,
            "run_start_wall_s": repr(self.start_wall_s), "first_tick": str(first_tick),
            "apf_mav_version": __version__, "config": self._config_json})
        with self._lock:
            self._segment = seg
            self._segments += 1
        return seg

    def _end_record(self, seg: _Segment, reason: str) -> dict[str, str]:
        return {"reason": reason, "ticks": str(seg.ticks),
                "first_tick": "" if seg.first_tick is None else str(seg.first_tick),
                "last_tick": "" if seg.last_tick is None else str(seg.last_tick),
                "dropped_total": str(self._dropped)}

    def _finish(self, reason: str) -> None:
        seg = self._segment
        if seg is None:
            return
        seg.finish(self._end_record(seg, reason))
        with self._lock:
            self._bytes_closed += seg.path.stat().st_size
            self._segment = None

    def _flush(self) -> None:
        seg = self._segment
        if seg is None:
            return
        seg.writer.flush()
        seg.flushes += 1
        os.fsync(seg.stream.fileno())
        files.make_room(self.folder, self.bounds, seg.path)
        self._check_free()

    def _check_free(self) -> None:
        free = files.free_bytes(self.folder)
        if free < self.bounds.min_free_bytes:
            raise OSError(f"only {free / files.MB:.0f} MB free on the disk of "
                          f"{self.folder}, below log.min_free_mb = "
                          f"{self.settings.min_free_mb:g} (and no older log left to delete)")

    def _fail(self, exc: Exception) -> None:
        what = (f"{exc}" if isinstance(exc, OSError)
                else f"{type(exc).__name__}: {exc} (a bug: please report it)")
        with self._lock:
            self._disabled = what
        log.error("flight log disabled: %s; the vehicle keeps flying, nothing more is "
                  "logged", what)
        seg = self._segment
        if seg is not None:
            with contextlib.suppress(Exception):
                seg.finish(self._end_record(seg, f"error: {what}"))
            seg.abandon()
        with self._lock:
            self._segment = None
        while True:  # let go of what is queued (the tick stopped adding)
            try:
                self._queue.get_nowait()
            except queue.Empty:
                return
