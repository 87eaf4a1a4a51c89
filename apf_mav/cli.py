"""The one entry point, ``apf-mav``: a thin dispatcher over the subcommands.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``. Those modules keep their top-level imports light (argparse only)
and import Zenoh, MAVLink and numpy inside ``run``, so ``apf-mav --help`` is instant.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# (command, sub-command or None, module, help)
_COMMANDS: list[tuple[str, str | None, str, str]] = [
    ("run", None, "apf_mav.companion.cli", "run the companion daemon"),
    ("sitl", None, "sitl.cli", "run the mock autopilot with the world simulator"),
    ("demo", None, "apf_mav.companion.demo", "mock autopilot, world and companion, end to end"),
    ("scenario", "run", "apf_mav.sim.cli", "offline closed-loop simulation of a scenario"),
    ("bench", None, "apf_mav.bench.cli", "planner quality, compute cost and latency"),
    ("config", "check", "apf_mav.companion.config_cli", "validate a companion config file"),
    ("tracks", "echo", "apf_mav.io.tracks_cli", "print tracks received over Zenoh"),
    ("tracks", "publish", "apf_mav.io.tracks_cli", "publish a synthetic moving track"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="apf-mav",
        description="Companion-computer planner: acceleration-aware potential fields over "
        "Zenoh tracks and MAVLink setpoints.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-vv for debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}
    for command, sub, module_name, help_text in _COMMANDS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # that part of the product is not built in this checkout
        if sub is None:
            p = top.add_parser(command, help=help_text, description=help_text)
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
            continue
        if command not in groups:
            gp = top.add_parser(command, help=f"{command} tools")
            groups[command] = gp.add_subparsers(dest="subcommand", required=True,
                                                metavar="SUBCOMMAND")
        p = groups[command].add_parser(sub, help=help_text, description=help_text)
        adder = getattr(module, f"add_{sub}_arguments", None) or module.add_arguments
        runner = getattr(module, f"run_{sub}", None) or module.run
        adder(p)
        p.set_defaults(_run=runner)
    return parser


def setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
                        datefmt="%H:%M:%S", stream=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.verbose, args.quiet)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
