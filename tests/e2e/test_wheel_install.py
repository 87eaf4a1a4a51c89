"""A plain install works from anywhere: the project is built into a wheel, the wheel is
installed into a fresh virtual environment outside the checkout (pip's cache and the
machine's package index reused), and the installed ``apf-mav`` runs from another folder:
the shipped configs and scenarios are found as package data, ``apf-mav demo`` captures
the goal with no collision, and ``apf-mav sitl`` with the shipped config serves MAVLink
until SIGINT, then exits cleanly."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from pymavlink import mavutil

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(420)]

ROOT = Path(__file__).resolve().parents[2]
_SKIP = shutil.ignore_patterns(".git", ".venv", "out", "build", "dist", "*.egg-info",
                               "__pycache__", ".*_cache", ".hypothesis")


def _env() -> dict[str, str]:
    """The environment without anything that could import the checkout instead."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _run(cmd: list[str | Path], cwd: Path, timeout_s: float,
         ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=timeout_s, check=False)


def _ok(res: subprocess.CompletedProcess[str]) -> str:
    assert res.returncode == 0, (res.args, res.stdout[-3000:], res.stderr[-3000:])
    return res.stdout


def test_wheel_in_a_fresh_venv_runs_demo_and_sitl_from_another_folder(tmp_path: Path,
                                                                      ) -> None:
    # 1. a wheel, built from a copy of the sources (the checkout stays untouched)
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=_SKIP)
    wheels = tmp_path / "wheels"
    _ok(_run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", wheels, src],
             tmp_path, 240))
    (wheel,) = wheels.glob("apf_mav-*.whl")
    # 2. a fresh venv (no system site-packages), the wheel installed with its dependencies
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py, apf = env_dir / "bin" / "python", env_dir / "bin" / "apf-mav"
    _ok(_run([py, "-m", "pip", "install", "-q", "--no-compile", wheel], tmp_path, 300))
    shutil.rmtree(src)  # nothing of the sources is left to lean on
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = _ok(_run([py, "-c", "import apf_mav, sitl; print(apf_mav.__file__, sitl.__file__)"],
                     elsewhere, 60))
    assert all(p.startswith(str(env_dir)) for p in where.split()), where

    # 3. the shipped files are there, by name
    listed = _ok(_run([apf, "config", "list"], elsewhere, 60))
    for name in ("companion.toml", "sitl.toml", "router.toml", "apf-mav.service",
                 "px4-serial-tls.toml", "ardupilot-rover-udp.toml"):
        assert name in listed
    companion = _ok(_run([apf, "config", "path", "companion"], elsewhere, 60)).strip()
    assert companion.startswith(str(env_dir))
    _ok(_run([apf, "config", "check", companion], elsewhere, 60))
    bad = _run([apf, "demo", "--scenario", "no_such_scenario"], elsewhere, 60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "yin2009_fig12" in bad.stderr

    # 4. the demo, captured
    demo = _run([apf, "demo", "--out", "out", "--duration", "10"], elsewhere, 240)
    logs = {p.name: p.read_text(errors="replace")[-2000:]
            for p in (elsewhere / "out").glob("*.log")}
    assert demo.returncode == 0, (demo.stdout[-3000:], demo.stderr[-2000:], logs)
    summary = json.loads((elsewhere / "out" / "summary.json").read_text())
    assert summary["captured"] is True and summary["collisions"] == 0
    assert (elsewhere / "out" / "trajectory.png").stat().st_size > 10_000

    # 5. `apf-mav sitl` with the shipped config: it serves MAVLink (heartbeats to the
    # ground-station port 14550, as PX4 SITL does) until SIGINT, then exits cleanly
    sitl_cfg = _ok(_run([apf, "config", "path", "sitl"], elsewhere, 60)).strip()
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=255)
    proc = subprocess.Popen([str(apf), "sitl", "--config", sitl_cfg], cwd=elsewhere,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
        assert hb is not None, "no HEARTBEAT from the mock autopilot"
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out[-3000:]
    finally:
        gcs.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
