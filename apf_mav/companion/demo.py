"""``apf-mav demo``: the mock autopilot with the world, and the companion(s), end to end.

Separate processes, like on a vehicle: ``apf-mav sitl`` (mock autopilot(s) and the world
simulator) and one ``apf-mav run`` per vehicle, each started with ``subprocess.Popen`` and
stopped by its own handle in ``finally``. They talk real Zenoh (embedded peers over
tcp/127.0.0.1, multicast scouting off, free ports) and real MAVLink over UDP loopback.
The generated configs, the processes' logs, ``summary.json``, ``trajectory.csv`` and
``trajectory.png`` go into ``--out``.

The scenario clock starts when every companion reports ENGAGED (the demo publishes on
``apf/world/start``); before that the world publishes the tracks held at their t = 0
state. A line per second shows the scenario time, each companion's state, its distance to
the goal and the smallest clearance. Exit status: 0 when the goal is captured (every
vehicle's, in a fleet scenario) with no collision, 1 otherwise, 2 on bad options.

A scenario whose ``[sitl]`` table has ``[[sitl.vehicles]]`` (e.g. ``crossing3``) flies
several vehicles, each with its own companion, goal and MAVLink port; they see each
other only through the fleet states on ``apf/fleet/<vehicle>/state``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

DEFAULT_SCENARIO = "yin2009_fig12"
SIGNING_ENV = "APF_MAV_SIGNING_KEY_FILE"
START_TIMEOUT_S = 90.0  # engage (take-off included) must finish within this
# The paper's goal accelerates to about 6 m/s by t = 12 s: the demo's rover is a fast one
# (the mock's defaults are 2 m/s and 1 m/s^2), with the planner's limits of 8 m/s, 4 m/s^2.
MARGIN_M = {"multicopter": 0.5, "rover": 1.0}
DELAY_MARGIN_M_PER_MS = 0.01
ROVER_RHO_0_M = 6.0
ROVER_MAX_SPEED_M_S = 6.5
# No acceleration feed-forward reaches an ArduPilot rover, nor any vehicle through MAVSDK
# (its offboard API has no velocity + acceleration setpoint): a longer moving interval
# makes the velocity command lead by more, so the vehicle keeps up with the goal.
NO_FF_PLANNER_DT_S = 0.6


def _feedforward_reaches(opts: DemoOptions) -> bool:
    """Rovers ignore acceleration (PX4) or refuse it (ArduPilot); MAVSDK cannot send it."""
    return opts.backend != "mavsdk" and opts.vehicle != "rover"
# ArduCopter's default WPNAV_ACCEL (2.5 m/s^2) is too slow to dodge the paper's obstacles.
VEHICLE_PARAMS: dict[tuple[str, str], dict[str, float]] = {
    ("ardupilot", "rover"): {"WP_SPEED": 8.0, "ATC_ACCEL_MAX": 4.0, "ACRO_TURN_RATE": 180.0},
    ("px4", "rover"): {"RO_SPEED_LIM": 8.0, "RO_ACCEL_LIM": 4.0, "RO_YAW_RATE_LIM": 180.0},
    ("ardupilot", "multicopter"): {"WPNAV_ACCEL": 500.0},
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME",
                        help="scenario name (config/scenarios/ or config/demo/) or path; "
                        f"default {DEFAULT_SCENARIO}; 'crossing3' flies three vehicles")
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


@dataclass(frozen=True, slots=True)
class DemoOptions:
    scenario: str
    out: Path
    backend: str
    dialect: str
    vehicle: str
    loss: float
    delay_ms: float
    duration_s: float | None
    takeoff_altitude_m: float
    seed: int
    signing: bool = False


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ------------------------------------------------------------------------- configs
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(data: dict[str, Any], prefix: str = "") -> str:
    """A small TOML writer for the generated configs (tables, arrays of tables, scalars)."""
    lines: list[str] = []
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in data.items()
              if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
    for k, v in data.items():
        if k not in tables and k not in arrays:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables.items():
        lines += ["", f"[{prefix}{k}]", to_toml(v, f"{prefix}{k}.")]
    for k, items in arrays.items():
        for item in items:
            lines += ["", f"[[{prefix}{k}]]", to_toml(item, f"{prefix}{k}.")]
    return "\n".join(line for line in lines if line is not None).strip("\n")


def resolve_demo_scenario(name: str) -> Path:
    """A path, a name in ``config/scenarios/``, or a name in ``config/demo/``."""
    from apf_mav.paths import config_dir
    from apf_mav.scenario import ScenarioError, resolve_scenario

    try:
        return resolve_scenario(name)
    except ScenarioError:
        cand = config_dir() / "demo" / f"{name}.toml"
        if cand.exists():
            return cand
        raise


def vehicle_names(scenario: Any) -> list[str]:
    extras = scenario.spec.sitl.get("vehicles") or []
    return [str(v["name"]) for v in extras] or ["uav1"]


def sitl_config(opts: DemoOptions, scenario_path: Path, names: list[str], zenoh_port: int,
                mav_ports: list[int], key_hex: str | None = None) -> dict[str, Any]:
    """The generated ``apf-mav sitl`` config."""
    faults: dict[str, Any] = {"seed": opts.seed}
    if opts.loss or opts.delay_ms:
        faults["both"] = {"loss_probability": opts.loss, "delay_ms": opts.delay_ms}
    autopilot: dict[str, Any] = {
        "dialect": opts.dialect, "vehicle": opts.vehicle,
        "links": [f"udpout://127.0.0.1:{mav_ports[0]}"], "faults": faults,
        "params": VEHICLE_PARAMS.get((opts.dialect, opts.vehicle), {})}
    if key_hex is not None:
        autopilot["signing"] = {"key_hex": key_hex}
    world: dict[str, Any] = {
        "scenario": str(scenario_path), "vehicle": names[0], "start_on": "key",
        "start_timeout_s": START_TIMEOUT_S, "seed": opts.seed, "status_rate_hz": 2.0,
        "out_dir": str(opts.out), "plane_z_ned_m": 0.0,
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{zenoh_port}"],
                  "connect": [], "multicast_scouting": False}}
    if opts.duration_s is not None:
        world["duration_s"] = opts.duration_s
    cfg: dict[str, Any] = {"autopilot": autopilot, "world": world}
    if len(names) > 1:
        cfg["vehicles"] = [{"name": n, "autopilot": {
            "system_id": i + 1, "links": [f"udpout://127.0.0.1:{mav_ports[i]}"]}}
            for i, n in enumerate(names)]
    return cfg


def companion_config(opts: DemoOptions, scenario: Any, name: str, index: int,
                     zenoh_port: int, mav_port: int,
                     peer_ports: list[int]) -> dict[str, Any]:
    """The generated ``apf-mav run`` config of vehicle ``name``.

    The planner takes the scenario's gains with limits a real vehicle has (the paper's are
    unlimited) and the implicit acceleration scheme (stable at any rate).
    """
    planner = dict(scenario.spec.planner)
    planner["max_speed_m_s"] = min(float(planner.get("max_speed_m_s", 8.0)), 8.0)
    planner["max_accel_m_s2"] = min(float(planner.get("max_accel_m_s2", 4.0)), 4.0)
    planner["acceleration_scheme"] = "implicit"
    # a safety margin on the robot's radius: the real-time loop sees the world through
    # noisy tracks and a lagging vehicle (a rover turns through its heading, later still)
    # (and more with an injected link delay, which the companion cannot measure)
    planner["robot_radius_m"] = (float(scenario.spec.robot.radius_m) + MARGIN_M[opts.vehicle]
                                 + DELAY_MARGIN_M_PER_MS * opts.delay_ms)
    if opts.vehicle == "rover":  # it must start turning earlier than a copter side-steps
        planner["rho_0"] = max(float(planner.get("rho_0", 4.0)), ROVER_RHO_0_M)
        planner["max_speed_m_s"] = min(planner["max_speed_m_s"], ROVER_MAX_SPEED_M_S)
    own = peer_ports[index]
    mav: dict[str, Any] = {"backend": opts.backend, "url": f"udpin://127.0.0.1:{mav_port}",
                           "target_sysid": index + 1, "own_sysid": index + 1}
    if opts.signing:  # the key file's path comes from the environment, as in production
        mav["signing_key_file"] = f"${{{SIGNING_ENV}}}"
    return {
        "vehicle": {"name": name, "dialect": opts.dialect, "type": opts.vehicle, "ndim": 2},
        "mavlink": mav,
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{own}"],
                  "connect": [f"tcp/127.0.0.1:{zenoh_port}"]
                  + [f"tcp/127.0.0.1:{p}" for p in peer_ports[:index]],
                  "multicast_scouting": False},
        "planner": planner,
        "estimation": {"ndim": 3, "max_consecutive_gated": 3},
        "engage": {"mode": "auto", "takeoff_altitude_m": opts.takeoff_altitude_m},
        "loop": {"rate_hz": 20.0, "max_climb_m_s": 1.5,
                 "planner_dt_s": 0.3 if _feedforward_reaches(opts) else NO_FF_PLANNER_DT_S},
        "failsafe": {"goal_stale_s": 1.0, "telemetry_stale_s": 0.5 + opts.delay_ms / 500.0},
        "status": {"rate_hz": 2.0},
    }


# ------------------------------------------------------------------------- processes
@contextmanager
def managed(cmd: list[str], log_path: Path,
            env: dict[str, str] | None = None) -> Iterator[subprocess.Popen[bytes]]:
    """A child process with its output in ``log_path``; stopped (SIGTERM, then SIGKILL
    after 5 s) by its own handle when the block ends."""
    with open(log_path, "wb") as log_file:
        proc = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env)
        try:
            yield proc
        finally:
            stop_process(proc)


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
    return proc.returncode


def apf_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "apf_mav", *args]


# ------------------------------------------------------------------------- progress
class Progress:
    """Follows the world's and the companions' status over Zenoh; starts the clock."""

    def __init__(self, session: Any, names: list[str], out: IO[str]) -> None:
        from apf_mav.io.zenoh_io import TrackSubscriber

        self.names = names
        self.out = out
        self.session = session
        self.sub = TrackSubscriber(session, ["apf/*/status"], 64)
        self.world: dict[str, Any] = {}
        self.companions: dict[str, dict[str, Any]] = {}
        self.started = False
        self._last_line = 0.0

    def poll(self) -> None:
        for key, payload, _ in self.sub.drain():
            try:
                msg = json.loads(payload)
            except ValueError:
                continue
            name = key.split("/")[1]
            if name == "world":
                self.world = msg
            elif name in self.names:
                self.companions[name] = msg
        if not self.started and all(
                self.companions.get(n, {}).get("state") == "ENGAGED" for n in self.names):
            self.session.put("apf/world/start", b"{}")
            self.started = True
            print("all engaged: scenario clock started", file=self.out, flush=True)
        self._line()

    def done(self) -> bool:
        return self.world.get("state") == "done"

    def _line(self) -> None:
        now = time.monotonic()
        if now - self._last_line < 1.0:
            return
        self._last_line = now
        t = self.world.get("t_s")
        parts = [f"t={t:6.2f}s" if isinstance(t, int | float) else "t=  wait"]
        for n in self.names:
            c = self.companions.get(n, {})
            d, clr = c.get("distance_to_goal_m"), c.get("min_clearance_m")
            parts.append(f"{n}: {c.get('state', '-'):<11} goal {_metres(d)}"
                         f"  clearance {_metres(clr)}")
        if "collisions" in self.world:
            parts.append(f"collisions {self.world['collisions']}")
        print("  ".join(parts), file=self.out, flush=True)

    def close(self) -> None:
        self.sub.close()


# ------------------------------------------------------------------------- the run
def run(args: argparse.Namespace) -> int:
    try:
        opts = _options(args)
    except ValueError as exc:
        print(f"apf-mav demo: {exc}", file=sys.stderr)
        return 2
    summary = run_demo(opts, sys.stdout)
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
                       signing=args.signing)


def write_configs(opts: DemoOptions) -> tuple[Path, list[tuple[str, Path]], int]:
    """Generate the configs into ``out/config``: (sitl config, [(vehicle, companion
    config)], the world's Zenoh port)."""
    from apf_mav.scenario import load_scenario

    path = resolve_demo_scenario(opts.scenario)
    scenario = load_scenario(path)
    names = vehicle_names(scenario)
    zport = _free_port(socket.SOCK_STREAM)
    mav_ports = [_free_port(socket.SOCK_DGRAM) for _ in names]
    peer_ports = [_free_port(socket.SOCK_STREAM) for _ in names]
    cdir = opts.out / "config"
    cdir.mkdir(parents=True, exist_ok=True)
    key_hex = None
    if opts.signing:
        key_hex = secrets.token_hex(32)
        key_path = cdir / "mavlink.key"
        key_path.write_text(key_hex + "\n")
        key_path.chmod(0o600)
    sitl_path = cdir / "sitl.toml"
    sitl_path.write_text(to_toml(sitl_config(opts, path.resolve(), names, zport, mav_ports,
                                             key_hex)) + "\n")
    companions = []
    for i, name in enumerate(names):
        p = cdir / f"companion_{name}.toml"
        p.write_text(to_toml(companion_config(opts, scenario, name, i, zport, mav_ports[i],
                                              peer_ports)) + "\n")
        companions.append((name, p))
    return sitl_path, companions, zport


def run_demo(opts: DemoOptions, out: IO[str]) -> dict[str, Any] | None:
    """Run the demo; returns the summary (None if the run produced none)."""
    from apf_mav.io.zenoh_io import loopback_settings, open_session

    opts.out.mkdir(parents=True, exist_ok=True)
    summary_path = opts.out / "summary.json"
    summary_path.unlink(missing_ok=True)
    sitl_path, companions, zport = write_configs(opts)
    names = [n for n, _ in companions]
    print(f"demo: scenario {opts.scenario}, {opts.dialect} {opts.vehicle}, {opts.backend}, "
          f"vehicles {names}, loss {opts.loss:g}, delay {opts.delay_ms:g} ms"
          f"{', signed' if opts.signing else ''} -> {opts.out}", file=out, flush=True)
    with ExitStack() as stack:
        sitl = stack.enter_context(managed(apf_cmd("sitl", "--config", str(sitl_path)),
                                           opts.out / "sitl.log"))
        env = dict(os.environ)
        if opts.signing:
            env[SIGNING_ENV] = str((opts.out / "config" / "mavlink.key").resolve())
        procs = {n: stack.enter_context(managed(apf_cmd("run", "--config", str(p)),
                                                opts.out / f"companion_{n}.log", env))
                 for n, p in companions}
        session = stack.enter_context(open_session(loopback_settings(connect=str(zport))))
        progress = Progress(session, names, out)
        stack.callback(progress.close)
        _follow(progress, sitl, procs, out)
        # the companions' last status messages, for the record
        (opts.out / "companions.json").write_text(json.dumps(progress.companions, indent=2)
                                                  + "\n")
        for n, proc in procs.items():
            code = stop_process(proc)
            print(f"companion {n} exited with status {code}", file=out, flush=True)
        stop_process(sitl, timeout_s=15.0)
    return _finish(opts, summary_path, names, out)


def _follow(progress: Progress, sitl: subprocess.Popen[bytes],
            procs: dict[str, subprocess.Popen[bytes]], out: IO[str]) -> None:
    t0 = time.monotonic()
    while sitl.poll() is None:
        progress.poll()
        dead = [n for n, p in procs.items() if p.poll() is not None]
        if dead:
            print(f"companion(s) {dead} exited early; see their logs", file=out, flush=True)
            return
        if not progress.started and time.monotonic() - t0 > START_TIMEOUT_S:
            print("not every companion engaged in time; see the logs", file=out, flush=True)
            return
        if progress.done():
            return
        time.sleep(0.1)


def _finish(opts: DemoOptions, summary_path: Path, names: list[str],
            out: IO[str]) -> dict[str, Any] | None:
    if not summary_path.exists():
        print(f"no {summary_path}: the run did not finish (see {opts.out}/*.log)", file=out)
        return None
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    try:
        plot_demo(opts.out, names, opts.scenario)
    except (OSError, ValueError) as exc:
        print(f"plot not written: {exc}", file=out)
    ttc = summary.get("time_to_capture_s")
    print(f"summary: captured {'at ' + format(ttc, '.2f') + ' s' if ttc is not None else 'no'}"
          f"; collisions {summary.get('collisions')}"
          f"; min clearance {_metres(summary.get('min_clearance_m')).strip()}"
          f"; final error {_metres(summary.get('final_position_error_m')).strip()}, "
          f"{_number(summary.get('final_velocity_error_m_s'))} m/s"
          f"; max speed {_number(summary.get('max_speed_m_s'))} m/s", file=out)
    ok = bool(summary.get("captured")) and summary.get("collisions") == 0
    print(f"result: {'goal captured, no collision' if ok else 'FAILED'}; wrote "
          f"{summary_path} and {opts.out / 'trajectory.png'}", file=out, flush=True)
    return summary


def _number(x: object) -> str:
    return f"{x:.2f}" if isinstance(x, int | float) else "-"


def _metres(x: object) -> str:
    """A distance for the progress line, fixed width; ``   -   `` when not known yet."""
    return f"{x:6.2f} m" if isinstance(x, int | float) else "     - m"


def plot_demo(out: Path, names: list[str], scenario: str | None = None) -> Path:
    """``trajectory.png`` from the world's trajectory CSV(s): robot, goal and obstacle
    paths in the x-y (north-east) plane, and, at the moment of the smallest clearance,
    the robot and every obstacle drawn with their sizes (from the scenario file)."""
    import csv

    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    from apf_mav.scenario import ScenarioError, load_scenario

    radii: list[float] = []
    robot_r = 0.0
    if scenario is not None:
        try:
            sc = load_scenario(scenario)
            radii = [o.radius_m for o in sc.obstacles]
            robot_r = sc.spec.robot.radius_m
        except ScenarioError:
            pass
    fig = Figure(figsize=(8, 5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for name in names:
        path = out / ("trajectory.csv" if len(names) == 1 else f"trajectory_{name}.csv")
        with open(path, encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            continue
        col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
        line = ax.plot(col["robot_x"], col["robot_y"], "-", label=f"{name} robot")[0]
        color = line.get_color()
        ax.plot(col["robot_x"][:1], col["robot_y"][:1], "o", color=color)
        ax.plot(col["goal_x"], col["goal_y"], "--", color=color, alpha=0.6,
                label=f"{name} goal")
        ax.plot(col["goal_x"][-1:], col["goal_y"][-1:], "x", color=color, markersize=9)
        clearance = col.get("min_clearance_m")
        i_min = (int(np.nanargmin(clearance))
                 if clearance is not None and np.isfinite(clearance).any() else None)
        if i_min is not None and robot_r > 0:
            ax.add_patch(Circle((col["robot_x"][i_min], col["robot_y"][i_min]), robot_r,
                                color=color, alpha=0.5))
        k = 1
        while f"obs{k}_x" in col and name == names[0]:
            obs = ax.plot(col[f"obs{k}_x"], col[f"obs{k}_y"], ":", label=f"obstacle {k}")[0]
            if i_min is not None and k <= len(radii):
                ax.add_patch(Circle((col[f"obs{k}_x"][i_min], col[f"obs{k}_y"][i_min]),
                                    radii[k - 1], color=obs.get_color(), alpha=0.3))
            k += 1
        if i_min is not None and name == names[0]:
            ax.annotate(f"closest, t = {col['t'][i_min]:.1f} s",
                        (col["robot_x"][i_min], col["robot_y"][i_min]),
                        textcoords="offset points", xytext=(8, -12), fontsize="small")
    ax.set_title(f"{scenario or 'demo'}: real processes over Zenoh and MAVLink")
    ax.set_xlabel("x1 = north (m)")
    ax.set_ylabel("x2 = east (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    target = out / "trajectory.png"
    fig.savefig(target, dpi=100)
    return target
