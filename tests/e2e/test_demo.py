"""``apf-mav demo`` end to end: real processes (``apf-mav sitl`` and ``apf-mav run``), real
Zenoh on loopback and real MAVLink over UDP. The paper's two moving obstacles (Fig. 12),
shortened to 10 s of scenario time (11 s with faults): the goal is captured with zero
collisions with both MAVLink backends (pymavlink on a PX4 multicopter and on an
ArduCopter: GUIDED takeoff, then velocity targets; MAVSDK on an ArduPilot rover), and
again with 10 % loss and 50 ms delay injected on the MAVLink link (both directions). Three
vehicles with their own companions cross without an inter-vehicle collision, as peers
and as clients of one Zenoh router. With ``--global`` the goal and obstacles are WGS84
tracks (message v2) and the capture is the same."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

DURATION_S = "10"

# Each backend with each dialect once, clean and with faults on the link. Whether the
# planner captures Fig. 12 on each vehicle (and with MAVSDK's config, no feed-forward) is
# checked offline through the daemon's own tick (tests/unit/test_chain.py); MAVSDK flying
# a PX4 multicopter also flies in tests/e2e/test_failsafe.py.
MATRIX = [
    ("pymavlink", "px4", "multicopter", 0.0, 0.0),
    ("pymavlink", "ardupilot", "multicopter", 0.0, 0.0),  # issue 9: Fig. 12 on ArduCopter
    ("mavsdk", "ardupilot", "rover", 0.0, 0.0),
    ("pymavlink", "px4", "multicopter", 0.1, 50.0),
    ("mavsdk", "ardupilot", "rover", 0.1, 50.0),
]


def _demo(out: Path, *extra: str, duration: str = DURATION_S,
          ) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apf_mav", "demo", "--out", str(out), "--duration",
         duration, *extra], capture_output=True, text=True, timeout=200, check=False)


def test_demo_with_global_tracks_captures_without_collision(tmp_path: Path) -> None:
    """The goal and the obstacles as WGS84 tracks (message v2, AMSL) around the mock's
    home: the companion places them with the GPS_GLOBAL_ORIGIN it asked the autopilot for."""
    res = _demo(tmp_path, "--global")
    logs = {p.name: p.read_text(errors="replace")[-3000:] for p in tmp_path.glob("*.log")}
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-2000:], logs)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["captured"] is True and summary["collisions"] == 0
    assert summary["min_clearance_m"] > 0.0
    sitl = tomllib.loads((tmp_path / "config" / "sitl.toml").read_text())
    assert sitl["world"]["frame"] == "global"
    companion_log = (tmp_path / "companion_uav1.log").read_text(errors="replace")
    assert "global tracks accepted" in companion_log


@pytest.mark.parametrize(("backend", "dialect", "vehicle", "loss", "delay_ms"), MATRIX,
                         ids=[f"{b}-{d}-{v}" + (f"-loss{lo:g}-delay{de:g}ms" if lo else "")
                              for b, d, v, lo, de in MATRIX])
def test_demo_captures_without_collision(tmp_path: Path, backend: str, dialect: str,
                                         vehicle: str, loss: float, delay_ms: float) -> None:
    # with faults the capture comes later (about 8.7 s instead of 7.8 s): one second more
    duration = str(float(DURATION_S) + (1.0 if loss else 0.0))
    res = _demo(tmp_path, "--backend", backend, "--dialect", dialect, "--vehicle", vehicle,
                "--loss", str(loss), "--delay-ms", str(delay_ms), duration=duration)
    logs = {p.name: p.read_text(errors="replace")[-3000:] for p in tmp_path.glob("*.log")}
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-2000:], logs)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["captured"] is True
    assert summary["collisions"] == 0
    assert summary["min_clearance_m"] > 0.0
    assert summary["duration_s"] == pytest.approx(float(duration), abs=0.1)
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000
    assert "goal captured, no collision" in res.stdout
    assert "companion uav1 exited with status 0" in res.stdout
    # the live progress showed the companion engaged while the scenario clock ran
    assert any(line.startswith("t=") and "ENGAGED" in line for line in res.stdout.splitlines())
    # the generated configs carried the options (faults on the autopilot's links)
    sitl = tomllib.loads((tmp_path / "config" / "sitl.toml").read_text())
    assert sitl["autopilot"]["dialect"] == dialect and sitl["autopilot"]["vehicle"] == vehicle
    aps = json.loads((tmp_path / "autopilots.json").read_text())
    faults = aps["uav1"]["faults"]
    if loss:
        assert sitl["autopilot"]["faults"]["both"] == {"loss_probability": loss,
                                                      "delay_ms": delay_ms}
        # the faults really hit the link, both ways: about `loss` of the packets dropped
        # (4 binomial sd), every packet that got through delayed
        for way in ("inbound", "outbound"):
            n, dropped = faults[way]["packets"], faults[way]["dropped"]
            assert n > 200, (way, faults)
            sd = (n * loss * (1 - loss)) ** 0.5
            assert abs(dropped - n * loss) <= 4 * sd, (way, faults)
            assert faults[way]["delayed"] >= n - dropped - 5, (way, faults)
    else:
        assert all(faults[w]["dropped"] == 0 for w in ("inbound", "outbound")), faults
    # the companion flew on setpoints the autopilot accepted, none with NaN
    assert aps["uav1"]["stats"]["setpoints_accepted"] > 100
    assert aps["uav1"]["stats"]["setpoints_with_nan"] == 0
    comp = tomllib.loads((tmp_path / "config" / "companion_uav1.toml").read_text())
    assert comp["mavlink"]["backend"] == backend
    # the companion went through its engage sequence and shut down braking to a hold
    log = (tmp_path / "companion_uav1.log").read_text()
    assert "-> ENGAGED" in log and "-> STOPPED" in log


def test_demo_bad_options_exit_2(tmp_path: Path) -> None:
    res = _demo(tmp_path, "--loss", "0.9")
    assert res.returncode == 2
    assert "--loss must be within 0..0.5" in res.stderr


def test_three_vehicles_cross_without_collision(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "apf_mav", "demo", "--scenario", "crossing3", "--out",
         str(tmp_path), "--duration", "14"], capture_output=True, text=True, timeout=200,
        check=False)
    logs = {p.name: p.read_text(errors="replace")[-2000:] for p in tmp_path.glob("*.log")}
    assert res.returncode == 0, (res.stdout[-3000:], logs)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["vehicles"]) == {"uav1", "uav2", "uav3"}
    assert summary["collisions"] == 0  # vehicle-vehicle contacts count (vehicle_clearance)
    assert summary["min_clearance_m"] > 0.0
    for name, per in summary["vehicles"].items():
        assert per["captured"] is True, name
        assert per["collisions"] == 0, name
    # each companion avoided the others only through their fleet states
    statuses = json.loads((tmp_path / "companions.json").read_text())
    for name in ("uav1", "uav2", "uav3"):
        assert statuses[name]["tracks"]["fleet"] == 2, statuses[name]
        assert statuses[name]["tracks"]["obstacles"] == 0
        comp = tomllib.loads((tmp_path / "config" / f"companion_{name}.toml").read_text())
        assert comp["status"].get("fleet_publish", True) and comp["vehicle"]["name"] == name
        assert f"companion {name} exited with status 0" in res.stdout
    sitl = tomllib.loads((tmp_path / "config" / "sitl.toml").read_text())
    assert [v["name"] for v in sitl["vehicles"]] == ["uav1", "uav2", "uav3"]


def test_three_vehicles_through_one_router(tmp_path: Path) -> None:
    """``--router``: one ``apf-mav router``, and the world, the three companions and the
    demo itself all Zenoh clients of it (no listen endpoint of their own, so they share
    only the router): every vehicle still sees the other two and none collides."""
    res = subprocess.run(
        [sys.executable, "-m", "apf_mav", "demo", "--scenario", "crossing3", "--router",
         "--out", str(tmp_path), "--duration", "14"], capture_output=True, text=True,
        timeout=200, check=False)
    logs = {p.name: p.read_text(errors="replace")[-2000:] for p in tmp_path.glob("*.log")}
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-2000:], logs)
    assert "through a Zenoh router" in res.stdout
    router = tomllib.loads((tmp_path / "config" / "router.toml").read_text())
    endpoint = router["zenoh"]["listen"][0]
    sitl = tomllib.loads((tmp_path / "config" / "sitl.toml").read_text())
    assert sitl["world"]["zenoh"]["mode"] == "client"
    assert sitl["world"]["zenoh"]["connect"] == [endpoint]
    statuses = json.loads((tmp_path / "companions.json").read_text())
    for name in ("uav1", "uav2", "uav3"):
        comp = tomllib.loads((tmp_path / "config" / f"companion_{name}.toml").read_text())
        assert comp["zenoh"]["mode"] == "client" and comp["zenoh"]["connect"] == [endpoint]
        assert comp["zenoh"]["listen"] == []
        assert statuses[name]["tracks"]["fleet"] == 2, statuses[name]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["collisions"] == 0 and summary["min_clearance_m"] > 0.0
    assert all(per["captured"] is True for per in summary["vehicles"].values()), summary


def test_signed_link_end_to_end(tmp_path: Path) -> None:
    """MAVLink 2 signing on both ends, the key given to the companion only through
    ``$APF_MAV_SIGNING_KEY_FILE``: every packet the companion took was correctly signed,
    and the autopilot (which checks what it receives) flew its setpoints."""
    res = _demo(tmp_path, "--signing")
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-2000:])
    comp = tomllib.loads((tmp_path / "config" / "companion_uav1.toml").read_text())
    assert comp["mavlink"]["signing_key_file"] == "${APF_MAV_SIGNING_KEY_FILE}"
    assert (tmp_path / "config" / "mavlink.key").stat().st_mode & 0o077 == 0
    link = json.loads((tmp_path / "companions.json").read_text())["uav1"]["link"]
    assert link["received"] > 100 and link["signed_ok"] == link["received"]
    assert link["signed_bad"] == 0 and link["setpoints_sent"] > 100
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["captured"] is True and summary["collisions"] == 0
    res = _demo(tmp_path / "refused", "--signing", "--backend", "mavsdk")
    assert res.returncode == 2 and "MAVSDK has no message signing" in res.stderr
