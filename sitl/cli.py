"""``apf-mav sitl --config FILE``: the mock autopilot(s) and the world simulator, together.

One process runs one mock autopilot per vehicle (MAVLink on the configured links) and the
world (tracks over Zenoh, the referee). Like PX4's SITL it runs until stopped: after the
scenario's end the world holds its tracks at their final state (``[world] after_end``:
``hold``, or ``loop``, or ``stop`` to end there) and the autopilots keep flying, so a
ground station or a script can stay connected. ``--duration S`` (``[world] duration_s``)
bounds the run: it ends by itself at that scenario time. On SIGINT/SIGTERM the handler
only sets a flag, the main loop then stops the world
(bounded), stops the autopilots, closes the Zenoh session, writes ``summary.json`` and
``trajectory.csv`` into the output directory and exits 0. A second SIGINT/SIGTERM exits
at once (status 130). If the orderly shutdown takes longer than ``_SHUTDOWN_BUDGET_S``,
the process exits anyway (status 1) so a supervisor is never left waiting.

Exit status: 0 a run that ended (by time or signal) and wrote its results; 1 the world
failed; 2 a config or scenario that cannot be used, or a MAVLink/Zenoh endpoint that cannot
be opened (the message says why).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sitl.config import SitlConfig

log = logging.getLogger(__name__)

_SHUTDOWN_BUDGET_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, type=Path, metavar="FILE",
                        help="sitl config (TOML), e.g. config/sitl.toml")
    parser.add_argument("--scenario", metavar="NAME",
                        help="scenario name or path (overrides [world] scenario)")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="output directory for summary.json and trajectory.csv "
                        "(overrides [world] out_dir)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="end the run by itself at this scenario time, seconds "
                        "(overrides [world] duration_s); default: run until SIGINT/SIGTERM")


def run(args: argparse.Namespace) -> int:
    from sitl.config import SitlConfigError, load_sitl_config

    try:
        cfg = _with_overrides(load_sitl_config(args.config), args)
    except SitlConfigError as exc:
        print(f"apf-mav sitl: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    with _signals_set(stop):
        return run_sitl(cfg, stop)


def _with_overrides(cfg: SitlConfig, args: argparse.Namespace) -> SitlConfig:
    from pydantic import ValidationError

    from sitl.config import SitlConfig, SitlConfigError

    world: dict[str, Any] = {}
    if args.scenario:
        world["scenario"] = args.scenario
    if args.out is not None:
        world["out_dir"] = str(args.out)
    if args.duration is not None:
        world["duration_s"] = args.duration
    if not world:
        return cfg
    data = cfg.model_dump()
    data["world"].update(world)
    try:
        return SitlConfig.model_validate(data)
    except ValidationError as exc:
        msgs = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise SitlConfigError(f"command-line override: {msgs}") from None


class _signals_set:
    """Install SIGINT/SIGTERM handlers that set ``stop``; a second signal forces exit."""

    def __init__(self, stop: threading.Event) -> None:
        self._stop = stop
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, _frame: object) -> None:
        if self._stop.is_set():
            os._exit(130)  # second signal: the user insists
        self._stop.set()

    def __enter__(self) -> _signals_set:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def run_sitl(cfg: SitlConfig, stop: threading.Event) -> int:
    """Run the autopilot(s) and the world until the run's bound (if any) or ``stop``.

    Returns the process exit status (see the module docstring). Callable from tests
    without a subprocess: set ``stop`` from another thread to end it.
    """
    from apf_mav.io.zenoh_io import open_session
    from apf_mav.scenario import ScenarioError, load_scenario
    from sitl.world import World, initial_position_ned, plan_vehicles

    try:
        scenario = load_scenario(cfg.world.scenario)
        vehicles = cfg.vehicle_autopilots()
        plans = plan_vehicles(scenario, [n for n, _ in vehicles], cfg.monitor.robot_radius_m)
    except (ScenarioError, ValueError) as exc:
        print(f"apf-mav sitl: {exc}", file=sys.stderr)
        return 2
    starts = {p.name: initial_position_ned(p) for p in plans}
    autopilots = _make_autopilots(vehicles, starts, cfg.world.seed)
    watchdog = _Watchdog(_SHUTDOWN_BUDGET_S)
    status = 1
    try:
        try:
            for ap in autopilots.values():
                ap.start()
            session = open_session(cfg.world.zenoh)
        except (OSError, ValueError) as exc:  # a port in use, an unusable endpoint
            print(f"apf-mav sitl: cannot start: {exc}", file=sys.stderr)
            return 2
        with session:
            world = World(scenario, session, {n: ap.truth for n, ap in autopilots.items()},
                          cfg.world, monitor=cfg.monitor, home=cfg.autopilot.home)
            world.start()
            try:
                _wait(world, stop, cfg.monitor.log_interval_s)
            finally:
                watchdog.start()
                status = _finish(world)
                _write_autopilot_report(world.settings.out_dir, autopilots)
    finally:
        watchdog.start()
        for ap in autopilots.values():
            ap.stop()
        watchdog.cancel()
    return status


def _make_autopilots(vehicles: list[tuple[str, Any]],
                     starts: dict[str, tuple[float, float, float]],
                     seed: int) -> dict[str, Any]:
    from sitl.autopilot import MockAutopilot

    return {name: MockAutopilot(ap_cfg, initial_position_ned=starts[name], seed=seed + i)
            for i, (name, ap_cfg) in enumerate(vehicles)}


def _wait(world: Any, stop: threading.Event, log_interval_s: float) -> None:
    next_log = time.monotonic() + log_interval_s
    said_done = False
    while not stop.is_set() and not world.ended.is_set():
        stop.wait(0.1)
        if world.done.is_set() and not said_done:
            said_done = True
            st = world.status()
            log.info("sitl: scenario %s complete (collisions %s); running until stopped "
                     "(Ctrl-C or SIGTERM)", st.get("scenario"), st.get("collisions"))
        elif time.monotonic() >= next_log and not said_done:
            next_log += log_interval_s
            _log_progress(world.status())
    if stop.is_set():
        log.info("sitl: signal received, shutting down")


def _log_progress(st: dict[str, Any]) -> None:
    if st.get("state") != "running":
        log.info("sitl: %s (start on %s), %d messages published", st.get("state"),
                 st.get("start_on", "?"), st.get("published", 0))
        return
    parts = [f"{name}: error {v['position_error_m']:.2f} m, clearance "
             f"{v['min_clearance_m'] if v['min_clearance_m'] is not None else float('inf'):.2f} m"
             for name, v in st.get("vehicles", {}).items()]
    log.info("sitl: t = %.1f / %.1f s, collisions %d; %s", st["t_s"], st["duration_s"],
             st["collisions"], "; ".join(parts))


def _finish(world: Any) -> int:
    """Stop the world, write and print its results; the exit status."""
    summary = world.stop()
    print(f"sitl: scenario {summary['scenario']}: {summary['duration_s']:.1f} s, "
          f"captured {summary['captured']}, collisions {summary['collisions']}, "
          f"min clearance {summary['min_clearance_m']}", flush=True)
    if world.settings.out_dir:
        print(f"sitl: results in {world.settings.out_dir}", flush=True)
    if world.error is not None:
        print(f"sitl: the world failed: {world.error}", file=sys.stderr)
        return 1
    return 0


def _write_autopilot_report(out_dir: Any, autopilots: dict[str, Any]) -> None:
    """``autopilots.json`` beside summary.json: per vehicle, what its mock autopilot
    saw and did (setpoints accepted/rejected, failsafes fired, faults injected on its
    MAVLink links), so a run's faults can be checked from outside the process."""
    if not out_dir:
        return
    report = {name: {"stats": ap.stats(), "faults": ap.fault_counters(),
                     "failsafe_events": [list(e) for e in ap.failsafe_events()],
                     "truth": {"mode": ap.truth().mode, "armed": ap.truth().armed}}
              for name, ap in autopilots.items()}
    path = Path(out_dir) / "autopilots.json"
    try:
        path.write_text(json.dumps(report, indent=2, default=str) + "\n", encoding="utf-8")
    except OSError as exc:
        log.warning("sitl: could not write %s: %s", path, exc)


class _Watchdog:
    """Force the process out if the shutdown has not finished within its budget."""

    def __init__(self, budget_s: float) -> None:
        self._timer = threading.Timer(budget_s, _force_exit)
        self._timer.daemon = True
        self._started = False

    def start(self) -> None:
        if not self._started:
            self._started = True
            self._timer.start()

    def cancel(self) -> None:
        self._timer.cancel()


def _force_exit() -> None:
    log.error("sitl: shutdown took longer than %.0f s, exiting anyway", _SHUTDOWN_BUDGET_S)
    logging.shutdown()
    os._exit(1)
