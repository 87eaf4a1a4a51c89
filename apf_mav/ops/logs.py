"""Log output: text lines for people, JSON lines for machines, journald priorities for both.

``apf-mav --log-format text`` (default) writes ``time level logger: message`` lines on
stderr; ``--log-format json`` writes one JSON object per line on stdout (python-json-logger)
with ``ts``, ``level``, ``priority`` (syslog 0-7), ``logger``, ``message`` and any
``extra=`` fields. When the stream is connected to the journal (systemd sets
``$JOURNAL_STREAM`` to the device and inode of that stream, systemd.exec(5)), each line
starts with sd-daemon(3)'s ``<N>`` prefix, which journald (``SyslogLevelPrefix=yes``, the
default) strips and stores as the entry's ``PRIORITY``, so ``journalctl -p warning``
works. On a terminal or a pipe the lines carry no prefix (plain JSON stays plain JSON).
"""

from __future__ import annotations

import logging
import os
import sys
from datetime import datetime
from typing import IO, Any

from pythonjsonlogger.json import JsonFormatter

LOG_FORMATS = ("text", "json")
TEXT_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


def journal_priority(levelno: int) -> int:
    """The syslog priority of a logging level: 2 critical, 3 error, 4 warning, 6 info,
    7 debug (levels between two names take the more severe)."""
    for threshold, priority in ((logging.CRITICAL, 2), (logging.ERROR, 3),
                                (logging.WARNING, 4), (logging.INFO, 6)):
        if levelno >= threshold:
            return priority
    return 7


def stream_is_journal(stream: IO[str], environ: dict[str, str] | None = None) -> bool:
    """True when ``stream`` is the journal stream systemd named in ``$JOURNAL_STREAM``
    (``<device>:<inode>``, systemd.exec(5)); a redirected stream is not."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    dev, sep, ino = value.partition(":")
    if not sep or not dev.isdigit() or not ino.isdigit():
        return False
    try:
        st = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):
        return False
    return (st.st_dev, st.st_ino) == (int(dev), int(ino))


class TextFormatter(logging.Formatter):
    """Text lines; with ``journal`` every line (tracebacks too) gets the ``<N>`` prefix."""

    def __init__(self, journal: bool = False) -> None:
        super().__init__(TEXT_FORMAT, datefmt="%H:%M:%S")
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        if not self.journal:
            return text
        prefix = f"<{journal_priority(record.levelno)}>"
        return "\n".join(prefix + line for line in text.splitlines())


class JsonLineFormatter(JsonFormatter):
    """One JSON object per record, on one line; the ``<N>`` prefix with ``journal``."""

    def __init__(self, journal: bool = False) -> None:
        super().__init__("%(asctime)s %(levelname)s %(name)s %(message)s",
                         rename_fields={"asctime": "ts", "levelname": "level",
                                        "name": "logger"})
        self.journal = journal

    def add_fields(self, log_data: dict[str, Any], record: logging.LogRecord,
                   message_dict: dict[str, Any]) -> None:
        super().add_fields(log_data, record, message_dict)
        log_data["priority"] = journal_priority(record.levelno)

    def formatTime(self, record: logging.LogRecord, datefmt: str | None = None) -> str:
        # ISO 8601 with milliseconds and the UTC offset: sortable, unambiguous
        return datetime.fromtimestamp(record.created).astimezone().isoformat(
            timespec="milliseconds")

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return f"<{journal_priority(record.levelno)}>{text}" if self.journal else text


def setup_logging(verbose: int = 0, quiet: bool = False, fmt: str = "text") -> None:
    """Configure the root logger once for the process (``apf-mav`` does this first)."""
    if fmt not in LOG_FORMATS:
        raise ValueError(f"log format must be one of {LOG_FORMATS}, got {fmt!r}")
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    stream = sys.stdout if fmt == "json" else sys.stderr
    journal = stream_is_journal(stream)
    handler = logging.StreamHandler(stream)
    handler.setFormatter(JsonLineFormatter(journal) if fmt == "json"
                         else TextFormatter(journal))
    logging.basicConfig(level=level, handlers=[handler], force=True)
