"""The demo's flight log (issue 14's must-show): ``apf-mav demo`` runs the companion as a
real ``apf-mav run`` process, which writes its flight log into ``DIR/flightlog``; the
file reads back through the ``mcap`` package's reader, ``apf-mav log replay`` reproduces
its setpoints bit for bit, ``log plot`` writes a PNG and ``log info`` summarises it (each
as the command a user types)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from flightlog_checks import png_size, read_back

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]


def _apf(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav", *args], capture_output=True,
                          text=True, timeout=240, check=False)


def test_the_demos_flight_log_replays_bit_for_bit(tmp_path: Path) -> None:
    res = _apf("demo", "--out", str(tmp_path), "--duration", "10")
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-2000:])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["captured"] is True and summary["collisions"] == 0
    logs = sorted((tmp_path / "flightlog").glob("apf-mav_uav1_*.mcap"))
    assert len(logs) == 1, logs
    path = logs[0]

    msgs = read_back(path)  # the mcap package's indexed reader; every message valid
    ticks = [m["index"] for _, m in msgs["/apf/tick"]]
    assert ticks == list(range(len(ticks))) and len(ticks) > 20 * 10
    states = [m["to"] for _, m in msgs["/apf/state"]]
    assert "ENGAGED" in states and states[-1] == "STOPPED"  # the whole run, to its exit
    assert msgs["/apf/setpoint"] and msgs["/apf/field"] and msgs["/viz/scene"]

    rep = _apf("log", "replay", str(path))
    assert rep.returncode == 0, (rep.stdout, rep.stderr)
    assert f"replayed {len(ticks)} ticks ({len(msgs['/apf/setpoint'])} setpoints" in rep.stdout
    assert "identical" in rep.stdout

    png = tmp_path / "flightlog.png"
    plot = _apf("log", "plot", str(path), "--out", str(png))
    assert plot.returncode == 0, plot.stderr
    assert png_size(png)[1] > 1000 and png.stat().st_size > 50_000

    info = _apf("log", "info", "--json", str(path))
    assert info.returncode == 0, info.stderr
    s = json.loads(info.stdout)
    assert s["complete"] and s["closed"] == "closed" and s["dropped_ticks"] == []
    assert s["ticks"] == len(ticks) and s["failsafes"] == []
    print("\n".join(_apf("log", "info", str(path)).stdout.splitlines()[:9]))
