"""Companion config: the shipped file is valid; bad keys, types and ranges are refused with
the key's path; environment interpolation; ``apf-mav config check``."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import pytest

from apf_mav.cli import main
from apf_mav.companion.config import ConfigError, config_from_dict
from apf_mav.companion.preflight import load_config
from apf_mav.paths import config_dir

pytestmark = pytest.mark.unit

SHIPPED = config_dir() / "companion.toml"


def shipped() -> dict[str, Any]:
    return tomllib.loads(SHIPPED.read_text(encoding="utf-8"))


def with_value(path: str, value: Any) -> dict[str, Any]:
    data = copy.deepcopy(shipped())
    *tables, key = path.split(".")
    node = data
    for t in tables:
        node = node.setdefault(t, {})
    node[key] = value
    return data


def test_shipped_config_is_valid_and_as_documented() -> None:
    cfg = load_config(SHIPPED, env={})
    assert cfg.vehicle.name == "uav1"
    assert cfg.loop.rate_hz == 20.0
    assert cfg.mavlink.signing_key_file is None  # ${APF_MAV_SIGNING_KEY_FILE:-} unset
    assert cfg.planner_config.yin2009.alpha_q == 3.0
    assert cfg.failsafe.shutdown_brake_s + cfg.failsafe.shutdown_hold_timeout_s <= 1.5


def test_minimal_config_takes_defaults() -> None:
    cfg = config_from_dict({"vehicle": {"name": "r1", "type": "rover"}}, env={})
    assert cfg.loop.rate_hz == 20.0 and cfg.engage.mode == "operator"
    assert cfg.planner_config.model == "yin2009"


# (key path, bad value, text the message must contain)
BAD = [
    ("vehicle.colour", "red", "unknown key"),
    ("vehicle.name", "uav/1", "pattern"),
    ("vehicle.name", "", "at least 1"),
    ("vehicle.dialect", "inav", "'px4' or 'ardupilot'"),
    ("vehicle.type", "plane", "multicopter"),
    ("vehicle.ndim", 4, "2 or 3"),
    ("loop.rate_hz", 0, "greater than or equal to 1"),
    ("loop.rate_hz", 101, "less than or equal to 100"),
    ("loop.rate_hz", "fast", "valid number"),
    ("loop.rate_hz", float("nan"), "less than or equal to 100"),
    ("loop.accel_feedforward", "yes please", "valid boolean"),
    ("loop.period", 0.05, "unknown key"),
    ("engage.mode", "always", "'auto' or 'operator'"),
    ("engage.takeoff_altitude_m", 0.1, "greater than or equal to 0.5"),
    ("engage.stream_before_mode_s", -1, "greater than or equal to 0"),
    ("failsafe.goal_stale_s", 0.0, "greater than or equal to 0.05"),
    ("failsafe.telemetry_stale_s", 11, "less than or equal to 10"),
    ("failsafe.after_brake", "rtl", "'hold' or 'land'"),
    ("failsafe.on_mode_change", "retake", "'release'"),
    ("failsafe.shutdown_brake_s", 0.9, "at most 1.5 s"),
    ("status.rate_hz", 50, "less than or equal to 10"),
    ("mavlink.backend", "dronekit", "'pymavlink' or 'mavsdk'"),
    ("mavlink.url", "udp:127.0.0.1:14540", "bad connection string"),
    ("mavlink.target_sysid", 0, "greater than or equal to 1"),
    ("mavlink.target_compid", 300, "less than or equal to 255"),
    ("mavlink.baud", 57600, "unknown key"),
    ("zenoh.mode", "mesh", "'peer', 'client' or 'router'"),
    ("zenoh.connect", ["127.0.0.1:7447"], "<protocol>/<address>"),
    ("zenoh.prefix", "apf/*", "wildcards"),
    ("zenoh.scouting", True, "unknown key"),
    ("estimation.k_sigma", 11, "less than or equal to 10"),
    ("estimation.gate_probability", 1.5, "less than 1"),
    ("estimation.kalman", {}, "unknown key"),
    ("planner.yin2009.alpha_q", -1.0, "out of range"),
    ("planner.yin2009.rho_0", 0, "out of range"),
    ("planner.model", "astar", "yin2009"),
    ("planner.yin2009.alpah_q", 3.0, "unknown key planner.yin2009.alpah_q"),
    ("planner.alpha_q", 3.0, "planner.alpha_q moved to [planner.yin2009] alpha_q"),
]


@pytest.mark.parametrize(("path", "value", "text"), BAD, ids=[f"{p}={v!r}" for p, v, _ in BAD])
def test_bad_value_is_refused_naming_its_key(path: str, value: Any, text: str) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict(with_value(path, value), env={})
    locs = [loc for loc, _ in info.value.problems]
    assert any(loc.startswith(path) for loc in locs), info.value.problems
    assert text in str(info.value), str(info.value)


def test_every_problem_is_listed_at_once() -> None:
    data = with_value("loop.rate_hz", 500)
    data["engage"]["mode"] = "maybe"
    data["planner"]["yin2009"]["eta_1"] = -3
    with pytest.raises(ConfigError) as info:
        config_from_dict(data, env={})
    locs = sorted(loc for loc, _ in info.value.problems)
    assert locs == ["engage.mode", "loop.rate_hz", "planner.yin2009.eta_1"]


def test_cross_field_rules() -> None:
    with pytest.raises(ConfigError, match=r"vehicle\.ndim: ndim must be 2 for type = 'rover'"):
        config_from_dict({"vehicle": {"name": "r", "type": "rover", "ndim": 3}}, env={})
    with pytest.raises(ConfigError, match="one loop period"):
        config_from_dict({"vehicle": {"name": "a"}, "loop": {"rate_hz": 1},
                          "failsafe": {"goal_stale_s": 0.5}}, env={})
    with pytest.raises(ConfigError, match="signing is not available with backend 'mavsdk'"):
        config_from_dict({"vehicle": {"name": "a"}, "mavlink": {
            "backend": "mavsdk", "signing_key_file": "/etc/key"}}, env={})


def test_environment_interpolation(tmp_path: Path) -> None:
    data = {"vehicle": {"name": "${APF_TEST_NAME}"},
            "mavlink": {"signing_key_file": "${APF_TEST_KEY:-}"},
            "zenoh": {"connect": ["tcp/${APF_TEST_HOST:-127.0.0.1}:7447"]}}
    cfg = config_from_dict(data, env={"APF_TEST_NAME": "uav7", "APF_TEST_KEY": "/k/key"})
    assert cfg.vehicle.name == "uav7"
    assert str(cfg.mavlink.signing_key_file) == "/k/key"
    assert cfg.zenoh.connect == ["tcp/127.0.0.1:7447"]
    cfg = config_from_dict(data, env={"APF_TEST_NAME": "uav7"})
    assert cfg.mavlink.signing_key_file is None
    with pytest.raises(ConfigError) as info:
        config_from_dict(data, env={})
    assert info.value.problems[0][0] == "vehicle.name"
    assert "APF_TEST_NAME is not set" in info.value.problems[0][1]


def test_config_check_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(SHIPPED)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "uav1" in out and "20 Hz" in out
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nname = "x"\n[loop]\nrate_hz = 0\n[planner.yin2009]\nalpha_q = -1\n')
    assert main(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "loop.rate_hz" in err and "greater than or equal to 1" in err
    assert "planner.yin2009.alpha_q" in err and "out of range" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("[vehicle\n")
    assert main(["config", "check", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["config", "check", str(tmp_path / "missing.toml")]) == 2
    assert "no such config file" in capsys.readouterr().err


def test_run_refuses_a_bad_config_with_exit_2(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nname = "x"\n[failsafe]\ngoal_stale_s = "soon"\n')
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "failsafe.goal_stale_s" in err and "valid number" in err
