"""Where flight-log files go, what they are called, and the bounds on them.

A run's files are ``apf-mav_<vehicle>_<UTC start>_<run id>_<segment>.mcap`` in the log
directory (``[log] dir``); a run is one daemon start, and its files are its segments
0, 1, 2, ... in order (a new one past ``max_file_mb``). Only files named so are counted and
deleted; the bounds are per directory: at most ``max_files`` files and ``max_total_mb``
bytes in all, and ``min_free_mb`` left free on the disk, the oldest files (by
modification time) deleted first, never the one being written.
"""

from __future__ import annotations

import contextlib
import logging
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

PREFIX = "apf-mav_"
SUFFIX = ".mcap"
_NAME = re.compile(r"^apf-mav_(?P<vehicle>[A-Za-z0-9_\-]+)_(?P<start>\d{8}T\d{6}Z)_"
                   r"(?P<run>[0-9a-f]{8})_(?P<segment>\d{3,})\.mcap$")
MB = 1_000_000


@dataclass(frozen=True, slots=True)
class Bounds:
    """The bounds, in files and bytes."""

    max_file_bytes: int
    max_files: int
    max_total_bytes: int
    min_free_bytes: int


def segment_name(vehicle: str, start_wall_s: float, run_id: str, segment: int) -> str:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(max(0.0, start_wall_s)))
    return f"{PREFIX}{vehicle}_{stamp}_{run_id[:8]}_{segment:03d}{SUFFIX}"


def parse_name(path: Path) -> tuple[str, str, int] | None:
    """(vehicle, run id, segment) of a log file's name, or None for another file."""
    m = _NAME.match(path.name)
    return None if m is None else (m["vehicle"], m["run"], int(m["segment"]))


def log_files(folder: Path) -> list[Path]:
    """The flight-log files in ``folder``, oldest first (modification time, then name)."""
    found = []
    for p in folder.glob(f"{PREFIX}*{SUFFIX}"):
        if parse_name(p) is None:
            continue
        with contextlib.suppress(OSError):  # deleted meanwhile
            found.append((p.stat().st_mtime, p.name, p))
    return [p for _, _, p in sorted(found)]


def run_segments(path: Path) -> list[Path]:
    """The segments of ``path``'s run in its folder, 0 up to ``path``, in order.

    Raises
    ------
    ValueError
        The name is not a flight log's, or a segment before it is missing (deleted by the
        bounds, or not copied along): replaying needs the run from its first tick.
    """
    me = parse_name(path)
    if me is None:
        raise ValueError(f"{path.name}: not a flight-log file name "
                         f"({PREFIX}<vehicle>_<start>_<run>_<segment>{SUFFIX})")
    vehicle, run, segment = me
    have = {}
    for p in path.parent.glob(f"{PREFIX}{vehicle}_*_{run}_*{SUFFIX}"):
        other = parse_name(p)
        if other is not None and other[1] == run:
            have[other[2]] = p
    missing = [k for k in range(segment) if k not in have]
    if missing:
        raise ValueError(f"{path.name} is segment {segment} of run {run}, and segment(s) "
                         f"{', '.join(map(str, missing))} of that run are not in "
                         f"{path.parent} (deleted by the log's size bounds, or not copied "
                         "along): a replay needs the run from its first tick")
    return [have[k] for k in range(segment + 1)]


def free_bytes(folder: Path) -> int:
    return int(shutil.disk_usage(folder).free)


def make_room(folder: Path, bounds: Bounds, current: Path | None = None) -> int:
    """Delete the oldest log files (never ``current``, the file being written or about to
    be) while the bounds would not hold with ``current`` at its full size: more than
    ``max_files`` files, more than ``max_total_bytes`` in all, or less than
    ``min_free_bytes`` free. Returns how many were deleted (the caller checks the free
    space again: other data may fill the disk); ``OSError`` if the folder cannot be read.
    """
    sizes: dict[Path, int] = {}
    for p in log_files(folder):
        if p != current:
            with contextlib.suppress(OSError):
                sizes[p] = p.stat().st_size
    total = sum(sizes.values())
    deleted = 0
    for p, size in list(sizes.items()):  # oldest first
        if not (len(sizes) + 1 > bounds.max_files
                or total + bounds.max_file_bytes > bounds.max_total_bytes
                or free_bytes(folder) < bounds.min_free_bytes):
            break
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.warning("flight log: cannot delete %s to keep the bounds: %s", p, exc)
            continue
        log.info("flight log: deleted %s (%.2f MB) to keep within the bounds", p.name,
                 size / MB)
        del sizes[p]
        total -= size
        deleted += 1
    return deleted
