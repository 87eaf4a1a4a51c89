"""``apf-mav config list|show|path``: the configs shipped inside the package.

A plain ``pip install`` has no source checkout, so the example configs and the systemd
unit are reached through the command line::

    apf-mav config list                                   # names and one-line summaries
    apf-mav config show companion > /etc/apf-mav/companion.toml   # copy, then edit
    apf-mav config path sitl                              # where it is installed

Exit status 0; 2 for a name that is not shipped (the message lists the names).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_list_arguments(parser: argparse.ArgumentParser) -> None:
    del parser  # no options


def add_show_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", metavar="NAME",
                        help="a shipped config (see `apf-mav config list`), e.g. companion")


def _summary(text: str) -> str:
    """The first comment line of a shipped file, without the ``#``."""
    for line in text.splitlines():
        if line.startswith("#") and line.strip("# "):
            return line.lstrip("# ").strip()
    return ""


def run_list(args: argparse.Namespace) -> int:
    from apf_mav.paths import config_dir, shipped_config_files

    names = shipped_config_files()
    width = max((len(n) for n in names), default=0)
    for name in names:
        text = (config_dir() / name).read_text(encoding="utf-8")
        print(f"{name:<{width}}  {_summary(text)}")
    return 0


def _find(name: str, command: str) -> Path | None:
    from apf_mav.paths import DataFileError, shipped_config

    try:
        return shipped_config(name)
    except DataFileError as exc:
        print(f"apf-mav config {command}: {exc}", file=sys.stderr)
        return None


def run_show(args: argparse.Namespace) -> int:
    path = _find(args.name, "show")
    if path is None:
        return 2
    sys.stdout.write(path.read_text(encoding="utf-8"))
    return 0


def run_path(args: argparse.Namespace) -> int:
    path = _find(args.name, "path")
    if path is None:
        return 2
    print(path)
    return 0
