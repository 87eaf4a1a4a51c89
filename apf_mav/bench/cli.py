"""``apf-mav bench --out DIR [--quick]``: quality, compute cost and latency in one run.

Writes ``DIR/bench.json`` (layout in :mod:`apf_mav.bench.report`) and
``DIR/quality.png`` (the planners compared). ``--quick`` runs about 30 scenarios, short
timing budgets and a short latency run (under about two minutes on two cores). The
hidden options ``--scenarios N`` (suite size), ``--no-latency`` and ``--tune`` (the
parameter search behind ``apf_mav.bench.params``) serve the smoke test and maintenance.
"""

from __future__ import annotations

import argparse

FULL_SCENARIOS = 320
QUICK_SCENARIOS = 30
DEFAULT_SEED = 2009


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="directory for bench.json and the plots (created if missing)")
    parser.add_argument("--quick", action="store_true",
                        help=f"about {QUICK_SCENARIOS} scenarios and short timing runs "
                        "(under about two minutes)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help=f"scenario suite seed (default {DEFAULT_SEED})")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes for the quality suite (default: up to 2)")
    parser.add_argument("--scenarios", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--no-latency", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--tune", action="store_true", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    import logging
    from pathlib import Path

    from apf_mav.bench.suite import BenchOptions, run_bench

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.tune:
        from apf_mav.bench.tune import run_tuning

        return run_tuning(out, quick=args.quick, workers=args.workers)
    count = args.scenarios or (QUICK_SCENARIOS if args.quick else FULL_SCENARIOS)
    if count < 1:
        logging.getLogger(__name__).error("--scenarios must be at least 1, got %d", count)
        return 2
    options = BenchOptions(out_dir=out, quick=args.quick, seed=args.seed, scenarios=count,
                           workers=args.workers, latency=not args.no_latency)
    data = run_bench(options)
    from apf_mav.bench.table import render_table

    print(render_table(data))
    print(f"\nwrote {out / 'bench.json'} and {out / 'quality.png'}")
    return 0
