"""``sitl.toml`` validation and the scenario-to-vehicle mapping (no network)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from apf_mav.paths import config_dir
from apf_mav.scenario import Scenario
from sitl.config import SitlConfigError, load_sitl_config
from sitl.world import initial_position_ned, plan_vehicles

pytestmark = pytest.mark.unit


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "sitl.toml"
    p.write_text(text)
    return p


def test_shipped_config_loads() -> None:
    cfg = load_sitl_config(config_dir() / "sitl.toml")
    assert cfg.world.vehicle == "uav1" and cfg.world.zenoh.multicast_scouting is False
    assert [n for n, _ in cfg.vehicle_autopilots()] == ["uav1"]


@pytest.mark.parametrize(("text", "where"), [
    ("[world]\ntrack_rate_hz = 0\n", "world.track_rate_hz"),
    ("[world]\ndropout_probability = 1.0\n", "world.dropout_probability"),
    ("[world]\nlatency = 5\n", "world.latency"),
    ('[world]\nstart_on = "soon"\n', "world.start_on"),
    ('[world.zenoh]\nlisten = ["nowhere"]\n', "world.zenoh.listen"),
    ("[monitor]\nrobot_radius_m = -1\n", "monitor.robot_radius_m"),
    ("[autopilot]\ndialect = \"inav\"\n", "autopilot.dialect"),
    ("[[vehicles]]\nname = \"a b\"\n", "vehicles.0.name"),
])
def test_bad_keys_and_values_are_named(tmp_path: Path, text: str, where: str) -> None:
    with pytest.raises(SitlConfigError) as err:
        load_sitl_config(write(tmp_path, text))
    assert where in str(err.value)


def test_vehicle_tables_merge_over_the_autopilot_table(tmp_path: Path) -> None:
    cfg = load_sitl_config(write(tmp_path, """
[autopilot]
dialect = "ardupilot"
params = { GUID_TIMEOUT = 2.0 }
[[vehicles]]
name = "uav1"
autopilot = { system_id = 1, links = ["udpout://127.0.0.1:15001"] }
[[vehicles]]
name = "uav2"
autopilot = { system_id = 2, links = ["udpout://127.0.0.1:15002"], params = { WPNAV_SPEED = 300 } }
"""))
    (n1, a1), (n2, a2) = cfg.vehicle_autopilots()
    assert (n1, a1.system_id, a1.links, a1.dialect) == (
        "uav1", 1, ["udpout://127.0.0.1:15001"], "ardupilot")
    assert (n2, a2.system_id, a2.params) == ("uav2", 2, {"GUID_TIMEOUT": 2.0, "WPNAV_SPEED": 300})


def test_a_bad_vehicle_autopilot_key_names_the_vehicle(tmp_path: Path) -> None:
    with pytest.raises(SitlConfigError) as err:
        load_sitl_config(write(tmp_path, '[[vehicles]]\nname = "uav7"\n'
                                         'autopilot = { sysid = 3 }\n'))
    assert "vehicles[0] (uav7).autopilot" in str(err.value) and "sysid" in str(err.value)
    with pytest.raises(SitlConfigError, match="unique"):
        load_sitl_config(write(tmp_path, '[[vehicles]]\nname = "a"\n[[vehicles]]\nname = "a"\n'))


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(SitlConfigError, match="no such config file"):
        load_sitl_config(tmp_path / "nope.toml")
    with pytest.raises(SitlConfigError, match="not valid TOML"):
        load_sitl_config(write(tmp_path, "[world\n"))


def _scenario(ndim: int = 2, sitl: dict | None = None) -> Scenario:
    z = [0.0] * ndim
    return Scenario.from_dict({
        "name": "s", "ndim": ndim, "duration_s": 5.0, "dt_s": 0.1,
        "robot": {"position": [1.0, 2.0, -3.0][:ndim], "radius_m": 0.4},
        "goal": {"motion": "constant_acceleration", "position": z}, "sitl": sitl or {}})


def test_plan_vehicles_maps_the_scenario_start_to_local_ned() -> None:
    (p,) = plan_vehicles(_scenario(2), ["uav1"])
    assert initial_position_ned(p) == (1.0, 2.0, 0.0)      # 2-D: on the ground
    assert p.radius_m == 0.4
    (p3,) = plan_vehicles(_scenario(3), ["uav1"], robot_radius_m=1.0)
    assert initial_position_ned(p3) == (1.0, 2.0, -3.0) and p3.radius_m == 1.0


def test_plan_vehicles_multi_and_its_errors() -> None:
    sc = _scenario(2, {"vehicles": [
        {"name": "a", "start": [0.0, 0.0]},
        {"name": "b", "start": [5.0, 0.0], "radius_m": 0.9,
         "goal": {"motion": "constant_acceleration", "position": [9.0, 9.0]}}]})
    a, b = plan_vehicles(sc, ["a", "b"])
    assert np.allclose(a.goal.at(1.0).pos, [0.0, 0.0]) and a.radius_m == 0.4
    assert np.allclose(b.goal.at(1.0).pos, [9.0, 9.0]) and b.radius_m == 0.9
    with pytest.raises(ValueError, match="'c' is not in"):
        plan_vehicles(sc, ["a", "c"])
    with pytest.raises(ValueError, match="describes one robot"):
        plan_vehicles(_scenario(2), ["a", "b"])
    bad = _scenario(2, {"vehicles": [{"name": "a", "start": [0.0, 0.0, 0.0]}]})
    with pytest.raises(ValueError, match="3 components"):
        plan_vehicles(bad, ["a"])
