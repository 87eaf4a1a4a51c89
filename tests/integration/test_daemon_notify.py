"""``apf-mav run`` under a fake systemd (a real AF_UNIX datagram socket in
``$NOTIFY_SOCKET``, ``$WATCHDOG_USEC`` set): READY=1 once its MAVLink link and Zenoh
session are open, STATUS= with the engagement state, WATCHDOG=1 from the loop while it
runs, no ping within one period once the process is stopped (SIGSTOP: a hung daemon),
pings again after SIGCONT, STOPPING=1 and a clean exit on SIGTERM. No autopilot is
needed: the loop ticks in WAIT_AUTOPILOT."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import tomli_w
from conftest import free_port, free_udp_port
from fake_systemd import FakeSystemd

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

WATCHDOG_S = 1.0  # pings every 0.5 s


def _config(tmp_path: Path) -> Path:
    cfg = {
        "vehicle": {"name": "uav1"},
        "mavlink": {"url": f"udpin://127.0.0.1:{free_udp_port()}"},
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{free_port()}"],
                  "connect": [], "multicast_scouting": False},
        "loop": {"rate_hz": 20.0},
    }
    path = tmp_path / "companion.toml"
    path.write_text(tomli_w.dumps(cfg))
    return path


def test_daemon_ready_status_watchdog_and_stopping(tmp_path: Path) -> None:
    with FakeSystemd.in_temp_dir(WATCHDOG_S) as systemd:
        env = dict(os.environ, **systemd.env())
        proc = subprocess.Popen([sys.executable, "-m", "apf_mav", "run", "--config",
                                 str(_config(tmp_path))], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        try:
            fields: list[str] = []
            deadline = time.monotonic() + 60
            while "READY=1" not in fields:
                msg = systemd.recv(max(0.1, deadline - time.monotonic()))
                assert msg is not None, "no READY=1"
                fields = msg[1]
            assert "STATUS=WAIT_AUTOPILOT" in fields
            # the loop pings every half period
            last = systemd.wait_for("WATCHDOG=1", 5.0)
            for _ in range(3):
                t = systemd.wait_for("WATCHDOG=1", 5.0)
                assert t - last < WATCHDOG_S
                last = t
            # a hung daemon: no ping for a whole period (one may have been on its way)
            proc.send_signal(signal.SIGSTOP)
            stopped_at = time.monotonic()
            msg = systemd.recv(WATCHDOG_S)
            if msg is not None:
                assert msg[0] - stopped_at < 0.1, msg
                msg = systemd.recv(WATCHDOG_S)
            assert msg is None, msg
            proc.send_signal(signal.SIGCONT)
            systemd.wait_for("WATCHDOG=1", 5.0)
            proc.send_signal(signal.SIGTERM)
            systemd.wait_for("STOPPING=1", 10.0)
            out, _ = proc.communicate(timeout=15)
            assert proc.returncode == 0, out
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=10)
