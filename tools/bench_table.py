"""Render a ``bench.json`` as the README's markdown tables.

Usage: ``python tools/bench_table.py path/to/bench.json
[--section quality|families|compute|daemon] [--mode exact|chain]`` (all sections and
modes by default). The layout is checked first; a malformed file is refused with the
reason.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from apf_mav.bench.report import MODE_NAMES, BenchFormatError, check_bench
from apf_mav.bench.table import (
    compute_table,
    family_table,
    latency_table,
    quality_table,
    render_table,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench_json", type=Path)
    parser.add_argument("--section", choices=("quality", "families", "compute", "daemon"),
                        default=None)
    parser.add_argument("--mode", choices=MODE_NAMES, default="exact",
                        help="the mode of the quality and families sections (default exact)")
    args = parser.parse_args(argv)
    try:
        data = json.loads(args.bench_json.read_text(encoding="utf-8"))
        check_bench(data)
    except (OSError, json.JSONDecodeError, BenchFormatError) as exc:
        print(f"{args.bench_json}: {exc}", file=sys.stderr)
        return 1
    block = data["modes"][args.mode]
    if args.section in ("quality", "families") and not block["ran"]:
        print(f"{args.bench_json}: mode {args.mode} did not run: {block['detail']}",
              file=sys.stderr)
        return 1
    if args.section == "quality":
        print(quality_table(block["quality"]))
    elif args.section == "families":
        print(family_table(block["quality_by_family"], data["suite"]["families"]))
    elif args.section == "compute":
        print(compute_table(data["compute"]))
    elif args.section == "daemon":
        print(latency_table(data))
    else:
        print(render_table(data))
    return 0


if __name__ == "__main__":
    sys.exit(main())
