"""The one entry point, ``apf-mav``: a thin dispatcher over the subcommands.

Each subcommand lives in a module exposing an ``add_arguments(parser)``-like function and a
``run(args) -> int``-like function, both named in :data:`COMMANDS`. Those modules keep
their top-level imports light (argparse only) and import Zenoh, MAVLink and numpy inside
``run``, so ``apf-mav --help`` is instant. Every module is part of the product: one that
cannot be imported is a broken install, reported as such (naming the module), never a
command that silently disappears from the help.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Command:
    """``apf-mav <name> [<sub>]``, implemented by ``module.<add>`` and ``module.<run>``."""

    name: str
    sub: str | None
    module: str
    help: str
    add: str = "add_arguments"
    run: str = "run"


COMMANDS: tuple[Command, ...] = (
    Command("run", None, "apf_mav.companion.cli", "run the companion daemon"),
    Command("sitl", None, "sitl.cli", "run the mock autopilot with the world simulator"),
    Command("demo", None, "apf_mav.demo.cli",
            "mock autopilot, world and companion, end to end"),
    Command("router", None, "apf_mav.ops.router_cli",
            "run a Zenoh router for a fleet (same TLS / user-password / ACL settings)"),
    Command("scenario", "run", "apf_mav.sim.cli", "offline closed-loop simulation of a scenario",
            "add_run_arguments", "run_run"),
    Command("bench", None, "apf_mav.bench.cli", "planner quality, compute cost and latency"),
    Command("config", "check", "apf_mav.companion.config_cli",
            "validate a companion config file"),
    Command("config", "list", "apf_mav.ops.config_cli", "list the shipped configs",
            "add_list_arguments", "run_list"),
    Command("config", "show", "apf_mav.ops.config_cli",
            "print a shipped config (to copy and edit)", "add_show_arguments", "run_show"),
    Command("config", "path", "apf_mav.ops.config_cli",
            "print where a shipped config is installed", "add_show_arguments", "run_path"),
    Command("log", "info", "apf_mav.log.cli", "summarise a flight log (MCAP)",
            "add_info_arguments", "run_info"),
    Command("log", "plot", "apf_mav.log.cli",
            "draw a flight log: trajectories and time series into a PNG",
            "add_plot_arguments", "run_plot"),
    Command("log", "replay", "apf_mav.log.cli",
            "re-run the tick on a flight log's inputs; exit 1 on any difference",
            "add_replay_arguments", "run_replay"),
    Command("tracks", "echo", "apf_mav.io.tracks_cli", "print tracks received over Zenoh",
            "add_echo_arguments", "run_echo"),
    Command("tracks", "publish", "apf_mav.io.tracks_cli", "publish a synthetic moving track",
            "add_publish_arguments", "run_publish"),
)


class BrokenInstall(RuntimeError):
    """A subcommand's module (or one of its two functions) cannot be loaded."""


def _load(command: Command) -> tuple[Callable[[argparse.ArgumentParser], None],
                                     Callable[[argparse.Namespace], Any]]:
    label = " ".join(p for p in (command.name, command.sub) if p)
    try:
        module = importlib.import_module(command.module)
    except ImportError as exc:
        raise BrokenInstall(f"command '{label}': cannot import module {command.module!r} "
                            f"({exc}); the installation is incomplete, reinstall "
                            "apf-mav") from None
    funcs = []
    for attr in (command.add, command.run):
        func = vars(module).get(attr)
        if not callable(func):
            raise BrokenInstall(f"command '{label}': module {command.module!r} has no "
                                f"function {attr}(); the installation is inconsistent, "
                                "reinstall apf-mav")
        funcs.append(func)
    return funcs[0], funcs[1]


def build_parser(commands: Sequence[Command] = COMMANDS) -> argparse.ArgumentParser:
    """The argument parser of every command; raises :class:`BrokenInstall`."""
    from apf_mav.ops.logs import LOG_FORMATS

    parser = argparse.ArgumentParser(
        prog="apf-mav",
        description="Companion-computer planner: acceleration-aware potential fields over "
        "Zenoh tracks and MAVLink setpoints.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-vv for debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    parser.add_argument("--log-format", choices=LOG_FORMATS, default="text",
                        help="text lines on stderr (default), or json: one JSON object per "
                        "line on stdout; either gets journald's <N> priority prefix when "
                        "its stream is the journal (systemd)")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}
    for command in commands:
        add, run = _load(command)
        if command.sub is None:
            p = top.add_parser(command.name, help=command.help, description=command.help)
        else:
            if command.name not in groups:
                gp = top.add_parser(command.name, help=f"{command.name} tools")
                groups[command.name] = gp.add_subparsers(dest="subcommand", required=True,
                                                         metavar="SUBCOMMAND")
            p = groups[command.name].add_parser(command.sub, help=command.help,
                                                description=command.help)
        add(p)
        p.set_defaults(_run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from apf_mav.ops.logs import setup_logging

    try:
        parser = build_parser()
    except BrokenInstall as exc:
        print(f"apf-mav: {exc}", file=sys.stderr)
        return 1
    args = parser.parse_args(argv)
    setup_logging(args.verbose, args.quiet, args.log_format)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
