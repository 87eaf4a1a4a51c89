"""The shipped files as package data, ``apf-mav config list|show|path|check`` on them, the
deployment examples, unknown names as one-line errors, and the dispatcher's refusal to
hide a command whose module is missing."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from apf_mav.cli import COMMANDS, BrokenInstall, Command, build_parser, main
from apf_mav.paths import (
    DataFileError,
    config_dir,
    demo_scenarios_dir,
    names_in,
    package_root,
    scenarios_dir,
    schemas_dir,
    shipped_config,
    shipped_config_files,
)
from apf_mav.scenario import ScenarioError, load_scenario

pytestmark = pytest.mark.unit

DEPLOYMENT_EXAMPLES = ("px4-serial-tls", "px4-serial-tls-router", "ardupilot-rover-udp")


def test_shipped_files_live_inside_the_package() -> None:
    import apf_mav

    root = package_root()
    assert root == Path(apf_mav.__file__).resolve().parent
    for folder in (config_dir(), scenarios_dir(), demo_scenarios_dir(), schemas_dir()):
        assert folder.is_relative_to(root) and folder.is_dir()
    assert "yin2009_fig12" in names_in(scenarios_dir())
    assert names_in(demo_scenarios_dir()) == ["crossing3"]
    assert (schemas_dir() / "track-v1.json").is_file()
    # every scenario loads by name
    for name in names_in(scenarios_dir()):
        assert load_scenario(name).spec.name


def test_pyproject_ships_every_data_file() -> None:
    """Each file under apf_mav/data matches a package-data pattern (so a wheel has it)."""
    from fnmatch import fnmatch

    root = package_root()
    data = tomllib.loads((root.parent / "pyproject.toml").read_text())
    patterns = data["tool"]["setuptools"]["package-data"]["apf_mav"]
    files = [p.relative_to(root).as_posix() for p in (root / "data").rglob("*") if p.is_file()
             and "__pycache__" not in p.parts]
    assert files
    missing = [f for f in files if not any(fnmatch(f, pat) for pat in patterns)]
    assert not missing, missing


def test_shipped_config_by_name_and_unknown_names_listed() -> None:
    assert shipped_config("companion") == config_dir() / "companion.toml"
    assert shipped_config("apf-mav.service").name == "apf-mav.service"
    with pytest.raises(DataFileError) as err:
        shipped_config("nope")
    assert "companion.toml" in str(err.value) and "\n" not in str(err.value)


def test_unknown_scenario_is_one_line_listing_the_names() -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("no_such_scenario")
    msg = str(err.value)
    assert "\n" not in msg and "yin2009_fig12" in msg and "yin2009_fig7" in msg


def test_config_show_path_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "show", "companion"]) == 0
    assert capsys.readouterr().out == (config_dir() / "companion.toml").read_text()
    assert main(["config", "path", "sitl"]) == 0
    assert capsys.readouterr().out.strip() == str(config_dir() / "sitl.toml")
    assert main(["config", "list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in shipped_config_files())
    assert main(["config", "show", "nope"]) == 2
    err = capsys.readouterr().err
    assert "no shipped config 'nope'" in err and "router.toml" in err


@pytest.mark.parametrize("name", [n for n in shipped_config_files() if n.endswith(".toml")
                                  and n not in ("sitl.toml", "zenoh-secure-example.toml")])
def test_config_check_passes_every_shipped_companion_and_router_config(
        name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Their keys and values everywhere; the files, devices and environment they name
    exist only on the machine they are meant for (the deployment examples name
    /etc/apf-mav/... and /dev/ttyAMA0), so those are checked where they exist."""
    args = ["config", "check", str(config_dir() / name)]
    if name in DEPLOYMENT_EXAMPLES or name.removesuffix(".toml") in DEPLOYMENT_EXAMPLES:
        args.insert(2, "--no-resources")
    assert main(args) == 0, capsys.readouterr().err
    assert f"{name}: OK" in capsys.readouterr().out


def test_deployment_examples_are_shipped_and_say_what_they_are() -> None:
    for name in DEPLOYMENT_EXAMPLES:
        data = tomllib.loads(shipped_config(name).read_text())
        assert data["zenoh"]["multicast_scouting"] is False
    px4 = tomllib.loads(shipped_config("px4-serial-tls").read_text())
    assert px4["vehicle"]["dialect"] == "px4"
    assert px4["mavlink"]["url"].startswith("serial://")
    assert px4["zenoh"]["mode"] == "client" and px4["zenoh"]["connect"][0].startswith("tls/")
    assert px4["zenoh"]["tls"]["enable_mtls"] and px4["zenoh"]["auth"]["password_env"]
    router = tomllib.loads(shipped_config("px4-serial-tls-router").read_text())
    assert router["zenoh"]["listen"][0].startswith("tls/")
    assert router["zenoh"]["auth"]["dictionary_file"]
    acl = router["zenoh"]["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rover = tomllib.loads(shipped_config("ardupilot-rover-udp").read_text())
    assert (rover["vehicle"]["dialect"], rover["vehicle"]["type"]) == ("ardupilot", "rover")
    assert rover["mavlink"]["url"].startswith("udpin://")


def test_config_check_names_router_problems(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "router.toml"
    path.write_text('[router]\n[zenoh]\nmode = "client"\nconnect = ["tcp/10.0.0.1:7447"]\n')
    assert main(["config", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "router config has mode" in err and "zenoh" in err


def test_every_command_module_loads() -> None:
    parser = build_parser()
    assert parser.parse_args(["router", "--config", "x.toml"]).command == "router"
    assert {c.name for c in COMMANDS} >= {"run", "sitl", "demo", "router", "scenario", "bench",
                                         "config", "tracks"}


def test_a_missing_command_module_is_an_error_naming_it() -> None:
    with pytest.raises(BrokenInstall, match=r"module 'apf_mav\.not_built' \(No module named"):
        build_parser([Command("ghost", None, "apf_mav.not_built", "a command never built")])
    with pytest.raises(BrokenInstall, match=r"has no function run_nothing\(\)"):
        build_parser([Command("ghost", None, "apf_mav.paths", "x", "names_in", "run_nothing")])


def test_a_broken_install_fails_loudly_from_the_entry_point() -> None:
    """``sitl.cli`` cannot be imported (as if the package were half installed): every
    ``apf-mav`` invocation says so, naming the module, and exits 1 (no traceback)."""
    code = ("import sys; sys.modules['sitl.cli'] = None; from apf_mav.cli import main; "
            "sys.exit(main(['config', 'list']))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=False)
    assert res.returncode == 1
    assert "command 'sitl': cannot import module 'sitl.cli'" in res.stderr
    assert "Traceback" not in res.stderr
