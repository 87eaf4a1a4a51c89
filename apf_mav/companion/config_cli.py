"""``apf-mav config check FILE``: validate a companion config and say exactly what is wrong.

Exit status 0 and a summary when the file is valid; 2 and every problem (dotted key path,
what is allowed, what was given) when it is not.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="companion config (TOML), e.g. config/companion.toml")


def run(args: argparse.Namespace) -> int:
    from apf_mav.companion.config import ConfigError, load_config, summary_lines

    try:
        cfg = load_config(args.file)
    except ConfigError as exc:
        print(f"{exc.source}: {len(exc.problems)} problem(s):", file=sys.stderr)
        for loc, msg in exc.problems:
            print(f"  {loc}: {msg}", file=sys.stderr)
        return 2
    print(f"{args.file}: OK")
    for line in summary_lines(cfg):
        print(f"  {line}")
    return 0
