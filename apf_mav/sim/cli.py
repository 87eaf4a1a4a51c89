"""``apf-mav scenario run SCENARIO --out DIR [--planner P]``: the offline closed loop.

Runs the scenario faster than real time (:func:`apf_mav.sim.runner.run_scenario`), writes
``summary.json``, ``trajectory.csv`` and ``trajectory.png`` into ``DIR`` and prints a short
summary. Exit codes: 0 done, 1 the outputs could not be written, 2 unusable scenario
file or planner settings (the message says what and where).
"""

from __future__ import annotations

import argparse
import sys

PLANNERS = ("yin2009", "ge_cui2002", "khatib1986")


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO",
                        help="scenario file, or a shipped scenario name (yin2009_fig9)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="directory for summary.json, trajectory.csv, trajectory.png")
    parser.add_argument("--planner", choices=PLANNERS, default=None,
                        help="override the scenario's planner (default: the file's)")


def _fmt(value: object, unit: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}{unit}"
    return f"{value}{unit}"


def run_run(args: argparse.Namespace) -> int:
    from apf_mav.scenario import ScenarioError, load_scenario
    from apf_mav.sim.runner import run_scenario, write_outputs

    try:
        scenario = load_scenario(args.scenario)
        result = run_scenario(scenario, args.planner)
    except ScenarioError as exc:
        print(f"apf-mav scenario run: {exc}", file=sys.stderr)
        return 2
    try:
        paths = write_outputs(result, args.out)
    except OSError as exc:
        print(f"apf-mav scenario run: cannot write the outputs into {args.out}: {exc}",
              file=sys.stderr)
        return 1
    s = result.summary
    print(f"{s['scenario']} with {s['planner']}: {s['duration_s']:.1f} s simulated, "
          f"{len(result.rows)} steps")
    print(f"  captured: {s['captured']} (at {_fmt(s['time_to_capture_s'], ' s')}), final "
          f"errors: position {_fmt(s['final_position_error_m'], ' m')}, velocity "
          f"{_fmt(s['final_velocity_error_m_s'], ' m/s')}, acceleration "
          f"{_fmt(s['final_acceleration_error_m_s2'], ' m/s^2')}")
    print(f"  collisions: {s['collisions']}, min clearance {_fmt(s['min_clearance_m'], ' m')}, "
          f"path {_fmt(s['path_length_m'], ' m')}, max speed {_fmt(s['max_speed_m_s'], ' m/s')}")
    for obs, t_in in zip(scenario.obstacles, result.first_active_times(), strict=True):
        print(f"  {obs.id}: repulsion first active at {_fmt(t_in, ' s')}")
    print(f"  wrote {paths['summary']}, {paths['trajectory']}, {paths['plot']}")
    return 0


# the dispatcher also accepts the plain names
add_arguments = add_run_arguments
run = run_run
