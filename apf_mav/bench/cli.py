"""``apf-mav bench --out DIR [--quick] [--modes exact,chain]``: quality, compute, latency.

Writes ``DIR/bench.json`` (layout in :mod:`apf_mav.bench.report`) and
``DIR/quality.png`` (the planners compared). ``--quick`` runs the first
:data:`QUICK_PER_FAMILY` scenarios of every family, short timing budgets and a
short latency run (about a minute on two cores). ``--modes`` chooses how the scenarios
are flown (``exact``: true states, kinematic robot; ``chain``: the daemon's own path
offline; both by default, a mode that is not available is noted). The hidden options
``--scenarios N`` (suite size), ``--no-latency`` and ``--tune`` (the parameter search
behind ``apf_mav.bench.params``, on the tuning suite) serve the smoke test and
maintenance.
"""

from __future__ import annotations

import argparse

#: The full suite has this many scenarios of each family, the quick one this many.
FULL_PER_FAMILY = 24
QUICK_PER_FAMILY = 2
DEFAULT_SEED = 2009  # apf_mav.bench.generator.REPORTED_SEED (kept light: no import here)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="directory for bench.json and the plots (created if missing)")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_PER_FAMILY} scenarios per family and short timing "
                        "runs (about a minute)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help=f"scenario suite seed (default {DEFAULT_SEED})")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes for the quality suite (default: up to 2)")
    parser.add_argument("--modes", default="exact,chain", metavar="LIST",
                        help="comma-separated bench modes: exact (true states, kinematic "
                        "robot), chain (the daemon's tick offline); default both")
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
    from apf_mav.bench.families import FAMILIES

    per_family = QUICK_PER_FAMILY if args.quick else FULL_PER_FAMILY
    count = args.scenarios if args.scenarios is not None else per_family * len(FAMILIES)
    if count < 1:
        logging.getLogger(__name__).error("--scenarios must be at least 1, got %d", count)
        return 2
    from apf_mav.bench.modes import parse_modes

    try:
        modes = parse_modes(args.modes)
    except ValueError as exc:
        logging.getLogger(__name__).error("--modes: %s", exc)
        return 2
    options = BenchOptions(out_dir=out, quick=args.quick, seed=args.seed, scenarios=count,
                           workers=args.workers, latency=not args.no_latency, modes=modes)
    data = run_bench(options)
    from apf_mav.bench.table import render_table

    print(render_table(data))
    print(f"\nwrote {out / 'bench.json'} and {out / 'quality.png'}")
    return 0
