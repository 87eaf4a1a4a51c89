"""The daemon's start-up and memory (issue 13 item 5), for ``apf-mav bench``.

- **start to first heartbeat**: ``apf-mav run`` is started as its own process with a
  ``udpout`` MAVLink URL pointing at a socket of this process (so it sends from its first
  tick, without waiting for an autopilot to pin); the time from just before the process is
  created to the arrival of its first HEARTBEAT, median of a few runs. Child processes
  run with bytecode caches allowed (as after ``pip install``, which compiles them).
- **resident memory**: the process's VmRSS two seconds after its first heartbeat (idle:
  no autopilot, no tracks); the daemon's RSS while flying and after a flood is measured
  by :mod:`apf_mav.bench.latency`.
- **what it imports**: a child process imports what ``apf-mav run`` imports (the
  command's module, the config, the service, the pymavlink backend) and reports the
  import time, the heaviest top-level packages by module count, and which of the heavy
  libraries the daemon must not load (scipy, matplotlib, jsonschema, filterpy, mavsdk)
  are loaded.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HEAVY = ("scipy", "matplotlib", "jsonschema", "filterpy", "mavsdk", "pandas")

_IMPORT_PROBE = """
import json, sys, time
t0 = time.perf_counter()
import apf_mav.companion.cli, apf_mav.companion.config, apf_mav.companion.service
import apf_mav.io.mavlink.pymavlink_backend, apf_mav.ops.systemd
dt = time.perf_counter() - t0
tops = {}
for name in sys.modules:
    top = name.split(".")[0]
    tops[top] = tops.get(top, 0) + 1
heavy = sorted(h for h in %r if h in sys.modules)
print(json.dumps({"import_s": dt, "modules": len(sys.modules), "heavy_loaded": heavy,
                  "largest": sorted(tops.items(), key=lambda kv: -kv[1])[:8]}))
"""


def child_env() -> dict[str, str]:
    """The environment for the daemon's processes: bytecode caches allowed."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MB (VmRSS), None if unreadable."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text(encoding="utf-8").splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _one_start(tmp: Path, timeout_s: float) -> tuple[float, float | None]:
    """(seconds to the first heartbeat, RSS MB two seconds later) of one daemon start."""
    from pymavlink.dialects.v20 import common as mavlink2

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", 0))
        port = int(udp.getsockname()[1])
        cfg = tmp / f"start-{port}.toml"
        cfg.write_text(f"""
[vehicle]
name = "bench"
dialect = "px4"
type = "multicopter"
[mavlink]
url = "udpout://127.0.0.1:{port}"
[zenoh]
listen = ["tcp/127.0.0.1:{_free_tcp_port()}"]
multicast_scouting = false
[status]
fleet_publish = false
fleet_subscribe = false
""", encoding="utf-8")
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "apf_mav", "-q", "run", "--config",
                                 str(cfg)], env=child_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        try:
            udp.settimeout(0.5)
            first = None
            while first is None:
                if time.perf_counter() - t0 > timeout_s:
                    raise RuntimeError(f"no heartbeat from the daemon within {timeout_s} s")
                if proc.poll() is not None:
                    raise RuntimeError(f"the daemon exited ({proc.returncode}) before its "
                                       "first heartbeat")
                try:
                    data, _ = udp.recvfrom(65535)
                except TimeoutError:
                    continue
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "HEARTBEAT":
                        first = time.perf_counter() - t0
            deadline = time.perf_counter() + 2.0
            while time.perf_counter() < deadline and proc.poll() is None:
                time.sleep(0.05)
            return first, rss_mb(proc.pid)
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)


def run_startup(quick: bool, notes: list[str]) -> dict[str, Any]:
    """Start-up time, idle RSS and imports of the daemon (see the module docstring)."""
    out: dict[str, Any] = {"first_heartbeat_s": None, "rss_idle_mb": None, "imports": None}
    runs = 3 if quick else 5
    try:
        probe = subprocess.run([sys.executable, "-c", _IMPORT_PROBE % (HEAVY,)],
                               env=child_env(), capture_output=True, text=True, timeout=60,
                               check=True)
        out["imports"] = json.loads(probe.stdout.strip().splitlines()[-1])
        with tempfile.TemporaryDirectory(prefix="apf-bench-start-") as tmp_s:
            starts = [_one_start(Path(tmp_s), 20.0) for _ in range(runs)]
        firsts = [s for s, _ in starts]
        rss = [r for _, r in starts if r is not None]
        out["first_heartbeat_s"] = {"p50": statistics.median(firsts), "max": max(firsts),
                                    "runs": firsts}
        out["rss_idle_mb"] = statistics.median(rss) if rss else None
    except (OSError, RuntimeError, ValueError, subprocess.SubprocessError) as exc:
        notes.append(f"latency: daemon start-up not measured: {type(exc).__name__}: {exc}")
    return out
