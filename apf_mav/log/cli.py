"""``apf-mav log info|plot|replay FILE``: the flight log on the ground.

Exit status: 0 done (``replay``: identical, bit for bit); 1 ``replay`` found a
difference or could not check every tick (a dropped tick, a missing segment); 2 a file
that cannot be read as a flight log (one line saying why).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


def _file(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE",
                        help="a flight-log file (apf-mav_<vehicle>_..._<segment>.mcap)")


def add_info_arguments(parser: argparse.ArgumentParser) -> None:
    _file(parser)
    parser.add_argument("--json", action="store_true", help="the summary as JSON")
    parser.add_argument("--capture-radius", type=float, default=None, metavar="M",
                        help="capture: position error below this (default 0.5 m)")
    parser.add_argument("--capture-speed", type=float, default=None, metavar="M_S",
                        help="capture: velocity error below this (default 0.5 m/s)")


def add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    _file(parser)
    parser.add_argument("--out", type=Path, default=None, metavar="PNG",
                        help="where to write the PNG (default: FILE with .png)")


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    _file(parser)
    parser.add_argument("--limit", type=int, default=20, metavar="N",
                        help="differences to print (default 20)")


def _fail(command: str, exc: Exception) -> int:
    print(f"apf-mav log {command}: {exc}", file=sys.stderr)
    return 2


def run_info(args: argparse.Namespace) -> int:
    from apf_mav.log.flight import read_flight
    from apf_mav.log.reader import LogFormatError
    from apf_mav.log.summary import CAPTURE_RADIUS_M, CAPTURE_SPEED_M_S, info_lines, summarise

    try:
        data = read_flight(args.file)
    except LogFormatError as exc:
        return _fail("info", exc)
    s = summarise(data, args.capture_radius or CAPTURE_RADIUS_M,
                  args.capture_speed or CAPTURE_SPEED_M_S)
    print(json.dumps(s, indent=2) if args.json else "\n".join(info_lines(s)))
    return 0


def run_plot(args: argparse.Namespace) -> int:
    from apf_mav.log.flight import read_flight
    from apf_mav.log.plot import plot_log
    from apf_mav.log.reader import LogFormatError

    out = args.out or args.file.with_suffix(".png")
    try:
        ext = plot_log(read_flight(args.file), out)
    except (LogFormatError, ValueError, OSError) as exc:
        return _fail("plot", exc)
    print(f"wrote {out}: north {ext.xlim[0]:.2f}..{ext.xlim[1]:.2f} m, east "
          f"{ext.ylim[0]:.2f}..{ext.ylim[1]:.2f} m, t {ext.t_range[0]:.2f}.."
          f"{ext.t_range[1]:.2f} s")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    from apf_mav.log.reader import LogFormatError
    from apf_mav.log.replay import replay_log, report_lines

    # the replayed tick logs its state changes as it did in flight: only with -v
    quiet = logging.getLogger("apf_mav.companion")
    level = quiet.level
    if not vars(args).get("verbose", 0):
        quiet.setLevel(logging.ERROR)
    try:
        result = replay_log(args.file, limit=max(0, args.limit))
    except (LogFormatError, ValueError) as exc:
        return _fail("replay", exc)
    finally:
        quiet.setLevel(level)
    print("\n".join(report_lines(result)))
    return 0 if result.ok else 1
