"""``apf-mav config check FILE``: validate a config and say exactly what is wrong.

A companion config (``apf-mav run``), or a router config (``apf-mav router``: a file with
a ``[router]`` table). Exit status 0 and a summary when the file is valid; 2 and every
problem (dotted key path, what is allowed, what was given) when it is not.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="companion or router config (TOML), e.g. "
                        "/etc/apf-mav/companion.toml")


def run(args: argparse.Namespace) -> int:
    from apf_mav.companion.config import ConfigError, config_from_dict, summary_lines
    from apf_mav.ops import router

    path = Path(args.file)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return _report(str(path), [("(file)", "no such config file")])
    except (OSError, UnicodeDecodeError) as exc:
        return _report(str(path), [("(file)", f"cannot read it: {exc}")])
    except tomllib.TOMLDecodeError as exc:
        return _report(str(path), [("(file)", f"not valid TOML: {exc}")])
    try:
        if router.is_router_config(data):
            lines = router.summary_lines(router.router_config_from_dict(data, str(path)))
        else:
            lines = summary_lines(config_from_dict(data, str(path)))
    except (ConfigError, router.RouterConfigError) as exc:
        return _report(exc.source, exc.problems)
    print(f"{args.file}: OK")
    for line in lines:
        print(f"  {line}")
    return 0


def _report(source: str, problems: list[tuple[str, str]]) -> int:
    print(f"{source}: {len(problems)} problem(s):", file=sys.stderr)
    for loc, msg in problems:
        print(f"  {loc}: {msg}", file=sys.stderr)
    return 2
