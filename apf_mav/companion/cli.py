"""``apf-mav run --config FILE``: the companion daemon.

SIGTERM and SIGINT only set a flag: the loop then brakes, hands over the hold mode and
exits within 2 s (``failsafe.shutdown_*``). A second signal forces the exit at once (the
vehicle still gets a zero setpoint and a hold request on the way out if the companion
owned it). Under systemd (``Type=notify``) it sends ``READY=1`` once the link and Zenoh
are up, ``WATCHDOG=1`` from the loop while it keeps its deadlines, ``STATUS=`` with the
engagement state and ``STOPPING=1`` (:mod:`apf_mav.ops.systemd`). With ``[log] enabled``
(the default) every tick goes to the flight log (:mod:`apf_mav.log`), whose writer
thread the loop never waits for; it is closed after the loop. Exit status: 0 clean
stop; 1 a runtime failure (link or Zenoh could not be opened); 2 a config that cannot be
used (every problem listed with its key path).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from apf_mav.log.writer import FlightLog

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, type=Path, metavar="FILE",
                        help="companion config (TOML), e.g. /etc/apf-mav/companion.toml "
                        "(a copy to edit: apf-mav config show companion)")


@contextlib.contextmanager
def _signals(stop: Callable[[], None]) -> Iterator[None]:
    seen = {"n": 0}

    def handler(signum: int, frame: FrameType | None) -> None:
        seen["n"] += 1
        if seen["n"] > 1:
            raise KeyboardInterrupt  # second signal: force
        stop()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _closing_log(flightlog: FlightLog | None) -> Iterator[None]:
    try:
        yield
    finally:
        if flightlog is not None:
            stats = flightlog.close()
            if stats.current is None and stats.files:
                log.info("flight log: %d ticks in %d file(s), %.2f MB, %d dropped",
                         stats.written, stats.files, stats.bytes / 1e6, stats.dropped)


def run(args: argparse.Namespace) -> int:
    from apf_mav.companion.config import ConfigError
    from apf_mav.companion.preflight import load_config
    from apf_mav.companion.service import Companion
    from apf_mav.io.mavlink import LinkError
    from apf_mav.log.writer import FlightLog
    from apf_mav.ops.systemd import Notifier

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"apf-mav run: {exc}", file=sys.stderr)
        return 2
    flightlog = FlightLog(cfg) if cfg.log.enabled else None
    companion = Companion(cfg, recorder=flightlog)
    notifier = Notifier()  # systemd Type=notify; a no-op outside systemd
    with _signals(companion.request_stop), contextlib.closing(notifier), \
            _closing_log(flightlog):
        try:
            with companion:
                notifier.ready(companion.state.value)
                try:
                    return companion.run(on_tick=notifier.tick)
                finally:
                    notifier.stopping()
        except (LinkError, ConnectionError) as exc:
            print(f"apf-mav run: {exc}", file=sys.stderr)
            return 1
