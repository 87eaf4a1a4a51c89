"""The demo's generated configs: ``apf-mav sitl``'s, one ``apf-mav run`` per vehicle, and
``apf-mav router``'s with ``--router`` (written with tomli-w into ``<out>/config``).

Zenoh topology. Without ``--router`` every process is a peer on tcp/127.0.0.1 with
scouting off: the world listens, each companion listens on its own port and connects to
the world and to every companion before it, so every pair is connected directly (a peer
does not forward for others). With ``--router`` one ``apf-mav router`` listens and every
process (world, companions, the demo's own progress session) is a client of it, with no
listen endpoint of its own: they share only the router.
"""

from __future__ import annotations

import math
import secrets
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported where used: `apf-mav --help` stays light
    from apf_mav.scenario import Scenario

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
# ArduCopter's default WPNAV_ACCEL (2.5 m/s^2) is too slow to dodge the paper's obstacles.
VEHICLE_PARAMS: dict[tuple[str, str], dict[str, float]] = {
    ("ardupilot", "rover"): {"WP_SPEED": 8.0, "ATC_ACCEL_MAX": 4.0, "ACRO_TURN_RATE": 180.0},
    ("px4", "rover"): {"RO_SPEED_LIM": 8.0, "RO_ACCEL_LIM": 4.0, "RO_YAW_RATE_LIM": 180.0},
    ("ardupilot", "multicopter"): {"WPNAV_ACCEL": 500.0},
}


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
    router: bool = False
    global_tracks: bool = False  # the world publishes WGS84 tracks (message v2)


@dataclass(frozen=True, slots=True)
class DemoConfigs:
    """What :func:`write_configs` wrote: the files and the Zenoh endpoint the demo's own
    session connects to (the world's, or the router's)."""

    sitl: Path
    companions: list[tuple[str, Path]]
    router: Path | None
    zenoh_endpoint: str


def to_toml(data: Mapping[str, Any]) -> str:
    """``data`` as TOML (tomli-w); ``ValueError`` for a NaN or infinity anywhere (a config
    never carries one)."""
    import tomli_w

    _check_finite(data, "")
    return tomli_w.dumps(data)


def _check_finite(value: Any, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"cannot write {value!r} to a config ({where or 'top level'})")
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_finite(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_finite(v, f"{where}[{i}]")


def resolve_demo_scenario(name: str) -> Path:
    """A path, a shipped scenario name, or a shipped demo scenario name (``crossing3``).

    Raises
    ------
    ScenarioError
        One line naming what was asked and every known name.
    """
    from apf_mav.paths import demo_scenarios_dir, names_in, scenarios_dir
    from apf_mav.scenario import ScenarioError, resolve_scenario

    try:
        return resolve_scenario(name)
    except ScenarioError:
        cand = demo_scenarios_dir() / f"{name}.toml"
        if cand.exists():
            return cand
    known = names_in(scenarios_dir()) + names_in(demo_scenarios_dir())
    raise ScenarioError(f"no scenario file or name {name!r}; known names: "
                        f"{', '.join(known) or '(none: the installation has no data files)'}")


def vehicle_names(scenario: Scenario) -> list[str]:
    extras = scenario.spec.sitl.get("vehicles") or []
    return [str(v["name"]) for v in extras] or ["uav1"]


def feedforward_reaches(opts: DemoOptions) -> bool:
    """Rovers ignore acceleration (PX4) or refuse it (ArduPilot); MAVSDK cannot send it."""
    return opts.backend != "mavsdk" and opts.vehicle != "rover"


def _peer(listen: list[str], connect: list[str]) -> dict[str, Any]:
    return {"mode": "peer", "listen": listen, "connect": connect, "multicast_scouting": False}


def _client(router: str) -> dict[str, Any]:
    return {"mode": "client", "listen": [], "connect": [router], "multicast_scouting": False}


def sitl_config(opts: DemoOptions, scenario_path: Path, names: list[str],
                zenoh: dict[str, Any], mav_ports: list[int],
                key_hex: str | None = None) -> dict[str, Any]:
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
        "out_dir": str(opts.out), "plane_z_ned_m": 0.0, "zenoh": zenoh}
    if opts.duration_s is not None:
        world["duration_s"] = opts.duration_s
    if opts.global_tracks:
        world["frame"] = "global"
    cfg: dict[str, Any] = {"autopilot": autopilot, "world": world}
    if len(names) > 1:
        cfg["vehicles"] = [{"name": n, "autopilot": {
            "system_id": i + 1, "links": [f"udpout://127.0.0.1:{mav_ports[i]}"]}}
            for i, n in enumerate(names)]
    return cfg


def companion_config(opts: DemoOptions, scenario: Scenario, name: str, index: int,
                     zenoh: dict[str, Any], mav_port: int) -> dict[str, Any]:
    """The generated ``apf-mav run`` config of vehicle ``name``.

    The planner takes the scenario's gains with limits a real vehicle has (the paper's are
    unlimited) and the implicit acceleration scheme (stable at any rate).
    """
    planner = dict(scenario.spec.planner)
    veh = planner["vehicle"] = dict(planner.get("vehicle", {}))
    yin = planner["yin2009"] = dict(planner.get("yin2009", {}))
    veh["max_speed_m_s"] = min(float(veh.get("max_speed_m_s", 8.0)), 8.0)
    veh["max_accel_m_s2"] = min(float(veh.get("max_accel_m_s2", 4.0)), 4.0)
    planner["scheme"] = {**planner.get("scheme", {}), "acceleration": "implicit"}
    # a safety margin on the robot's radius: the real-time loop sees the world through
    # noisy tracks and a lagging vehicle (a rover turns through its heading, later still)
    # (and more with an injected link delay, which the companion cannot measure)
    veh["robot_radius_m"] = (float(scenario.spec.robot.radius_m) + MARGIN_M[opts.vehicle]
                             + DELAY_MARGIN_M_PER_MS * opts.delay_ms)
    if opts.vehicle == "rover":  # it must start turning earlier than a copter side-steps
        yin["rho_0"] = max(float(yin.get("rho_0", 4.0)), ROVER_RHO_0_M)
        veh["max_speed_m_s"] = min(veh["max_speed_m_s"], ROVER_MAX_SPEED_M_S)
    mav: dict[str, Any] = {"backend": opts.backend, "url": f"udpin://127.0.0.1:{mav_port}",
                           "target_sysid": index + 1, "own_sysid": index + 1}
    if opts.signing:  # the key file's path comes from the environment, as in production
        mav["signing_key_file"] = f"${{{SIGNING_ENV}}}"
    return {
        "vehicle": {"name": name, "dialect": opts.dialect, "type": opts.vehicle, "ndim": 2},
        "mavlink": mav,
        "zenoh": zenoh,
        "planner": planner,
        "estimation": {"ndim": 3, "max_consecutive_gated": 3},
        "engage": {"mode": "auto", "takeoff_altitude_m": opts.takeoff_altitude_m},
        # operator commands from this computer only, as the shipped config (the companion
        # then writes its session's access control; everything is on loopback here)
        "commands": {"operators": [{"interfaces": ["lo"]}]},
        "loop": {"rate_hz": 20.0, "max_climb_m_s": 1.5,
                 "planner_dt_s": 0.3 if feedforward_reaches(opts) else NO_FF_PLANNER_DT_S},
        "failsafe": {"goal_stale_s": 1.0, "telemetry_stale_s": 0.5 + opts.delay_ms / 500.0},
        "status": {"rate_hz": 2.0},
        "log": {"dir": str(opts.out / "flightlog")},  # every vehicle's, by name
    }


def router_config(endpoint: str) -> dict[str, Any]:
    """The generated ``apf-mav router`` config: plain tcp on loopback, scouting off."""
    return {"router": {"name": "demo-router"},
            "zenoh": {"mode": "router", "listen": [endpoint], "connect": [],
                      "multicast_scouting": False}}


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _write(path: Path, data: Mapping[str, Any]) -> Path:
    path.write_text(to_toml(data), encoding="utf-8")
    return path


def write_configs(opts: DemoOptions) -> DemoConfigs:
    """Generate every config into ``<out>/config`` (ports chosen free now)."""
    from apf_mav.scenario import load_scenario

    path = resolve_demo_scenario(opts.scenario)
    scenario = load_scenario(path)
    names = vehicle_names(scenario)
    mav_ports = [free_port(socket.SOCK_DGRAM) for _ in names]
    cdir = opts.out / "config"
    cdir.mkdir(parents=True, exist_ok=True)
    key_hex = None
    if opts.signing:
        key_hex = secrets.token_hex(32)
        key_path = cdir / "mavlink.key"
        key_path.write_text(key_hex + "\n")
        key_path.chmod(0o600)
    router_path = None
    if opts.router:
        endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        router_path = _write(cdir / "router.toml", router_config(endpoint))
        world_zenoh = _client(endpoint)
        companion_zenoh = [_client(endpoint) for _ in names]
    else:
        endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        own = [f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}" for _ in names]
        world_zenoh = _peer([endpoint], [])
        companion_zenoh = [_peer([own[i]], [endpoint, *own[:i]]) for i in range(len(names))]
    sitl_path = _write(cdir / "sitl.toml", sitl_config(opts, path.resolve(), names,
                                                       world_zenoh, mav_ports, key_hex))
    companions = [(name, _write(cdir / f"companion_{name}.toml", companion_config(
        opts, scenario, name, i, companion_zenoh[i], mav_ports[i])))
        for i, name in enumerate(names)]
    return DemoConfigs(sitl_path, companions, router_path, endpoint)
