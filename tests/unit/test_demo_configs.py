"""The demo's generated configs (tomli-w), its two Zenoh topologies, and the one plotter
drawing the world's trajectory CSV (no processes, no network)."""

from __future__ import annotations

import csv
import itertools
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from apf_mav.companion.preflight import load_config
from apf_mav.demo.configs import DemoOptions, to_toml, write_configs
from apf_mav.ops.router import load_router_config
from apf_mav.scenario import load_scenario
from apf_mav.sim.plot import plot_world_csv
from apf_mav.sim.runner import trajectory_columns
from sitl.config import load_sitl_config

pytestmark = pytest.mark.unit


def _opts(out: Path, scenario: str = "crossing3", router: bool = False) -> DemoOptions:
    return DemoOptions(scenario=scenario, out=out, backend="pymavlink", dialect="px4",
                       vehicle="multicopter", loss=0.0, delay_ms=0.0, duration_s=None,
                       takeoff_altitude_m=2.5, seed=0, router=router)


def test_to_toml_round_trips_and_refuses_non_finite_numbers() -> None:
    data = {"a": 1, "b": 0.1, "s": 'quo"te', "l": [1.5, 2.0], "t": {"x": True, "y": [1, 2]},
            "arr": [{"n": "uav1"}, {"n": "uav2"}], "e": []}
    assert tomllib.loads(to_toml(data)) == data
    with pytest.raises(ValueError, match=r"t\.y\[1\]"):
        to_toml({"t": {"y": [1.0, math.nan]}})


def test_peer_topology_connects_every_pair(tmp_path: Path) -> None:
    cfgs = write_configs(_opts(tmp_path))
    assert cfgs.router is None
    world = load_sitl_config(cfgs.sitl).world.zenoh
    assert world.mode == "peer" and world.listen == [cfgs.zenoh_endpoint]
    comps = {name: load_config(path) for name, path in cfgs.companions}
    assert list(comps) == ["uav1", "uav2", "uav3"]
    listens = {name: c.zenoh.listen[0] for name, c in comps.items()}
    for c in comps.values():
        assert c.zenoh.mode == "peer" and cfgs.zenoh_endpoint in c.zenoh.connect
    # a peer does not forward for others: every pair must be connected one way or the other
    for a, b in itertools.combinations(comps, 2):
        assert listens[b] in comps[a].zenoh.connect or listens[a] in comps[b].zenoh.connect


def test_router_topology_every_process_a_client_of_one_router(tmp_path: Path) -> None:
    cfgs = write_configs(_opts(tmp_path, router=True))
    assert cfgs.router is not None
    router = load_router_config(cfgs.router)
    assert router.zenoh.mode == "router" and router.zenoh.listen == [cfgs.zenoh_endpoint]
    world = load_sitl_config(cfgs.sitl).world.zenoh
    for z in [world] + [load_config(p).zenoh for _, p in cfgs.companions]:
        assert z.mode == "client" and z.connect == [cfgs.zenoh_endpoint] and z.listen == []
        assert z.multicast_scouting is False


def test_single_vehicle_configs_carry_the_options(tmp_path: Path) -> None:
    cfgs = write_configs(_opts(tmp_path, scenario="yin2009_fig12"))
    ((name, path),) = cfgs.companions
    cfg = load_config(path)
    assert name == "uav1" and cfg.engage.mode == "auto"
    sitl = tomllib.loads(cfgs.sitl.read_text())
    assert Path(sitl["world"]["scenario"]).name == "yin2009_fig12.toml"
    assert sitl["autopilot"]["links"] == [f"udpout://127.0.0.1:{cfg.mavlink.url.rsplit(':', 1)[1]}"]


def test_plot_world_csv_draws_the_world_trajectory(tmp_path: Path) -> None:
    """A synthetic run in DESIGN.md's trajectory.csv columns: the robot on a straight
    line, the goal ahead of it, two obstacles crossing; the PNG is written."""
    scenario = load_scenario("yin2009_fig12")
    cols = trajectory_columns(len(scenario.obstacles))
    t = np.linspace(0.0, 5.0, 51)
    with open(tmp_path / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for tk in t:
            row = dict.fromkeys(cols, 0.0)
            row.update(t=tk, robot_x=2.5 + tk, robot_y=10.0, goal_x=10 + 2 * tk, goal_y=10.0,
                       min_clearance_m=abs(tk - 2.5) + 0.3, repulsing=float("nan"),
                       obs1_x=5.0, obs1_y=5 + tk, obs2_x=9.0, obs2_y=15 - tk)
            w.writerow([row[c] for c in cols])
    png = plot_world_csv(tmp_path, ["uav1"], scenario, title="yin2009_fig12")
    assert png == tmp_path / "trajectory.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with pytest.raises(ValueError, match="no trajectory rows"):
        (tmp_path / "empty").mkdir()
        (tmp_path / "empty" / "trajectory.csv").write_text(",".join(cols) + "\n")
        plot_world_csv(tmp_path / "empty", ["uav1"], scenario)
