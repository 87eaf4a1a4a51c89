"""``apf-mav config check FILE``: validate a config and say exactly what is wrong.

A companion config (``apf-mav run``), or a router config (``apf-mav router``: a file with
a ``[router]`` table). The check is the very validation the daemon runs before it starts
(:func:`apf_mav.companion.preflight.load_config`, :func:`apf_mav.ops.router
.load_router_config`): the keys and values, then the files, devices and environment
variables the config names and Zenoh's own checks. So a file that passes the check runs
(what only the run can show stays a runtime failure: a port in use, a router that is
down). Exit status 0 and a summary when the file is valid; 2 and every problem (dotted key
path, what is wrong, what to do) when it is not.

``--no-resources`` checks the keys and values only: for a file meant for another machine
(the shipped deployment examples name /etc/apf-mav/... files and devices that exist only
there). Such a file may still fail to run here.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="companion or router config (TOML), e.g. "
                        "/etc/apf-mav/companion.toml")
    parser.add_argument("--no-resources", action="store_true",
                        help="check keys and values only, not the files, devices and "
                        "environment variables the config names (for a file to be "
                        "deployed on another machine)")


def run(args: argparse.Namespace) -> int:
    from apf_mav.companion.config import ConfigError, read_toml, summary_lines
    from apf_mav.companion.preflight import load_config
    from apf_mav.ops import router

    resources = not args.no_resources
    try:
        data = read_toml(args.file)
        if router.is_router_config(data):
            lines = router.summary_lines(router.load_router_config(args.file,
                                                                   resources=resources))
        else:
            lines = summary_lines(load_config(args.file, resources=resources))
    except (ConfigError, router.RouterConfigError) as exc:
        return _report(exc.source, exc.problems)
    print(f"{args.file}: OK" + ("" if resources else " (keys and values only)"))
    for line in lines:
        print(f"  {line}")
    return 0


def _report(source: str, problems: list[tuple[str, str]]) -> int:
    print(f"{source}: {len(problems)} problem(s):", file=sys.stderr)
    for loc, msg in problems:
        print(f"  {loc}: {msg}", file=sys.stderr)
    return 2
