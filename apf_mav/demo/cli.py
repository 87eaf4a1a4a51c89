"""``apf-mav demo``: the mock autopilot with the world, and the companion(s), end to end.

Separate processes, like on a vehicle: ``apf-mav sitl`` (mock autopilot(s) and the world
simulator) and one ``apf-mav run`` per vehicle (and with ``--router`` one
``apf-mav router``), each started with ``subprocess.Popen`` and stopped by its own handle
in ``finally``. They talk real Zenoh (tcp/127.0.0.1, multicast scouting off, free ports:
peers connected to each other, or with ``--router`` clients of one router) and real
MAVLink over UDP loopback. The generated configs (:mod:`apf_mav.demo.configs`), the
processes' logs, ``summary.json``, ``trajectory.csv`` and ``trajectory.png`` go into
``--out``.

The scenario clock starts when every companion reports ENGAGED (the demo publishes on
``apf/world/start``); before that the world publishes the tracks held at their t = 0
state. A line per second shows the scenario time, each companion's state, its distance to
the goal and the smallest clearance. Exit status: 0 when the goal is captured (every
vehicle's, in a fleet scenario) with no collision, 1 otherwise, 2 on bad options or an
unknown scenario (one line listing the known names).

A scenario whose ``[sitl]`` table has ``[[sitl.vehicles]]`` (e.g. ``crossing3``) flies
several vehicles, each with its own companion, goal and MAVLink port; they see each
other only through the fleet states on ``apf/fleet/<vehicle>/state``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import IO, Any

from apf_mav.demo.configs import DEFAULT_SCENARIO, DemoConfigs, DemoOptions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME",
                        help="a shipped scenario name or a scenario file; default "
                        f"{DEFAULT_SCENARIO}; 'crossing3' flies three vehicles")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), metavar="DIR",
                        help="output directory (default out/demo)")
    parser.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                        help="the companion's MAVLink backend")
    parser.add_argument("--dialect", choices=("px4", "ardupilot"), default="px4")
    parser.add_argument("--vehicle", choices=("multicopter", "rover"), default="multicopter")
    parser.add_argument("--loss", type=float, default=0.0, metavar="P",
                        help="MAVLink packet loss probability injected both ways (0..0.5)")
    parser.add_argument("--delay-ms", type=float, default=0.0, metavar="MS",
                        help="MAVLink delay injected both ways (ms, 0..500)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="scenario seconds to run (default the scenario's duration_s)")
    parser.add_argument("--takeoff-altitude", type=float, default=2.5, metavar="M",
                        help="multicopter flight altitude above home (m)")
    parser.add_argument("--seed", type=int, default=0, help="sensor and fault seed")
    parser.add_argument("--signing", action="store_true",
                        help="MAVLink 2 signing on both ends (pymavlink backend): a fresh "
                        "key in DIR/config/mavlink.key, given to the companion through "
                        "$APF_MAV_SIGNING_KEY_FILE")
    parser.add_argument("--global", dest="global_tracks", action="store_true",
                        help="the world publishes the goal and obstacles as WGS84 global "
                        "tracks (message v2) around the autopilot's home; each companion "
                        "places them with the origin its autopilot announces")
    parser.add_argument("--router", action="store_true",
                        help="run an `apf-mav router` and make every process a Zenoh "
                        "client of it (as a fleet deployment does)")


def run(args: argparse.Namespace) -> int:
    from apf_mav.scenario import ScenarioError

    try:
        opts = _options(args)
    except ValueError as exc:
        print(f"apf-mav demo: {exc}", file=sys.stderr)
        return 2
    try:
        summary = run_demo(opts, sys.stdout)
    except ScenarioError as exc:
        print(f"apf-mav demo: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except ConnectionError as exc:
        print(f"apf-mav demo: {exc}", file=sys.stderr)
        return 1
    if summary is None:
        return 1
    ok = bool(summary.get("captured")) and summary.get("collisions") == 0
    return 0 if ok else 1


def _options(args: argparse.Namespace) -> DemoOptions:
    if not 0.0 <= args.loss <= 0.5:
        raise ValueError(f"--loss must be within 0..0.5, got {args.loss}")
    if not 0.0 <= args.delay_ms <= 500.0:
        raise ValueError(f"--delay-ms must be within 0..500, got {args.delay_ms}")
    if args.duration is not None and not 1.0 <= args.duration <= 600.0:
        raise ValueError(f"--duration must be within 1..600 s, got {args.duration}")
    if args.signing and args.backend == "mavsdk":
        raise ValueError("--signing needs --backend pymavlink (MAVSDK has no message "
                         "signing)")
    return DemoOptions(scenario=args.scenario, out=args.out, backend=args.backend,
                       dialect=args.dialect, vehicle=args.vehicle, loss=args.loss,
                       delay_ms=args.delay_ms, duration_s=args.duration,
                       takeoff_altitude_m=args.takeoff_altitude, seed=args.seed,
                       signing=args.signing, router=args.router,
                       global_tracks=args.global_tracks)


def _session_settings(configs: DemoConfigs) -> Any:
    from apf_mav.io.zenoh_io import ZenohSettings, loopback_settings

    if configs.router is not None:
        return ZenohSettings(mode="client", connect=[configs.zenoh_endpoint],
                             multicast_scouting=False)
    return loopback_settings(connect=configs.zenoh_endpoint)


def _open_client_when_up(configs: DemoConfigs, router: subprocess.Popen[bytes],
                         timeout_s: float = 30.0) -> Any:
    """The demo's client session, retried until the router accepts it."""
    from apf_mav.io.zenoh_io import open_session

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(_session_settings(configs))
        except ConnectionError:
            if router.poll() is not None or time.monotonic() > deadline:
                raise ConnectionError(f"the Zenoh router did not come up on "
                                      f"{configs.zenoh_endpoint} (see router.log)") from None
            time.sleep(0.2)


def run_demo(opts: DemoOptions, out: IO[str]) -> dict[str, Any] | None:
    """Run the demo; returns the summary (None if the run produced none).

    Raises
    ------
    ScenarioError
        The scenario is not found or not valid.
    """
    from apf_mav.demo.configs import SIGNING_ENV, START_TIMEOUT_S, write_configs
    from apf_mav.demo.processes import Progress, apf_cmd, follow, managed, stop_process
    from apf_mav.io.zenoh_io import open_session

    configs = write_configs(opts)
    opts.out.mkdir(parents=True, exist_ok=True)
    summary_path = opts.out / "summary.json"
    summary_path.unlink(missing_ok=True)
    names = [n for n, _ in configs.companions]
    print(f"demo: scenario {opts.scenario}, {opts.dialect} {opts.vehicle}, {opts.backend}, "
          f"vehicles {names}, loss {opts.loss:g}, delay {opts.delay_ms:g} ms"
          f"{', signed' if opts.signing else ''}"
          f"{', through a Zenoh router' if opts.router else ''} -> {opts.out}",
          file=out, flush=True)
    with ExitStack() as stack:
        session = None
        if configs.router is not None:
            # clients fail at once while nothing listens: the router first, then everyone
            router = stack.enter_context(managed(
                apf_cmd("router", "--config", str(configs.router)), opts.out / "router.log"))
            session = stack.enter_context(_open_client_when_up(configs, router))
        sitl = stack.enter_context(managed(apf_cmd("sitl", "--config", str(configs.sitl)),
                                           opts.out / "sitl.log"))
        env = dict(os.environ)
        if opts.signing:
            env[SIGNING_ENV] = str((opts.out / "config" / "mavlink.key").resolve())
        procs = {n: stack.enter_context(managed(apf_cmd("run", "--config", str(p)),
                                                opts.out / f"companion_{n}.log", env))
                 for n, p in configs.companions}
        if session is None:
            session = stack.enter_context(open_session(_session_settings(configs)))
        progress = Progress(session, names, out)
        stack.callback(progress.close)
        follow(progress, sitl, procs, out, START_TIMEOUT_S)
        # the companions' last status messages, for the record
        (opts.out / "companions.json").write_text(json.dumps(progress.companions, indent=2)
                                                  + "\n")
        for n, proc in procs.items():
            code = stop_process(proc)
            print(f"companion {n} exited with status {code}", file=out, flush=True)
        stop_process(sitl, timeout_s=15.0)
    return _finish(opts, summary_path, names, out)


def _finish(opts: DemoOptions, summary_path: Path, names: list[str],
            out: IO[str]) -> dict[str, Any] | None:
    from apf_mav.demo.configs import resolve_demo_scenario
    from apf_mav.demo.processes import metres
    from apf_mav.scenario import load_scenario
    from apf_mav.sim.plot import plot_world_csv

    if not summary_path.exists():
        print(f"no {summary_path}: the run did not finish (see {opts.out}/*.log)", file=out)
        return None
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    try:
        plot_world_csv(opts.out, names, load_scenario(resolve_demo_scenario(opts.scenario)),
                       title=opts.scenario)
    except (OSError, ValueError) as exc:
        print(f"plot not written: {exc}", file=out)
    ttc = summary.get("time_to_capture_s")
    print(f"summary: captured {'at ' + format(ttc, '.2f') + ' s' if ttc is not None else 'no'}"
          f"; collisions {summary.get('collisions')}"
          f"; min clearance {metres(summary.get('min_clearance_m')).strip()}"
          f"; final error {metres(summary.get('final_position_error_m')).strip()}, "
          f"{_number(summary.get('final_velocity_error_m_s'))} m/s"
          f"; max speed {_number(summary.get('max_speed_m_s'))} m/s", file=out)
    ok = bool(summary.get("captured")) and summary.get("collisions") == 0
    print(f"result: {'goal captured, no collision' if ok else 'FAILED'}; wrote "
          f"{summary_path} and {opts.out / 'trajectory.png'}; the companions' flight logs "
          f"in {opts.out / 'flightlog'} (apf-mav log info|plot|replay FILE)", file=out,
          flush=True)
    return summary


def _number(x: object) -> str:
    return f"{x:.2f}" if isinstance(x, int | float) else "-"
