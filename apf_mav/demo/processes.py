"""The demo's child processes (each stopped by its own handle) and its progress line."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def managed(cmd: list[str], log_path: Path,
            env: dict[str, str] | None = None) -> Iterator[subprocess.Popen[bytes]]:
    """A child process with its output in ``log_path``; stopped (SIGTERM, then SIGKILL
    after 5 s) by its own handle when the block ends."""
    with open(log_path, "wb") as log_file:
        proc = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env)
        try:
            yield proc
        finally:
            stop_process(proc)


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
    return proc.returncode


def apf_cmd(*args: str) -> list[str]:
    """``apf-mav ARGS`` run by this very interpreter (the installed package, any cwd)."""
    return [sys.executable, "-m", "apf_mav", *args]


def metres(x: object) -> str:
    """A distance for the progress line, fixed width; ``     - m`` when not known yet."""
    return f"{x:6.2f} m" if isinstance(x, int | float) else "     - m"


class Progress:
    """Follows the world's and the companions' status over Zenoh; starts the clock."""

    def __init__(self, session: Any, names: list[str], out: IO[str]) -> None:
        from apf_mav.io.zenoh_io import TrackSubscriber

        self.names = names
        self.out = out
        self.session = session
        self.sub = TrackSubscriber(session, ["apf/*/status"], 64)
        self.world: dict[str, Any] = {}
        self.companions: dict[str, dict[str, Any]] = {}
        self.started = False
        self._last_line = 0.0

    def poll(self) -> None:
        for key, payload, _ in self.sub.drain():
            try:
                msg = json.loads(payload)
            except ValueError:
                continue
            name = key.split("/")[1]
            if name == "world":
                self.world = msg
            elif name in self.names:
                self.companions[name] = msg
        if not self.started and all(
                self.companions.get(n, {}).get("state") == "ENGAGED" for n in self.names):
            self.session.put("apf/world/start", b"{}")
            self.started = True
            print("all engaged: scenario clock started", file=self.out, flush=True)
        self._line()

    def done(self) -> bool:
        return self.world.get("state") == "done"

    def _line(self) -> None:
        now = time.monotonic()
        if now - self._last_line < 1.0:
            return
        self._last_line = now
        t = self.world.get("t_s")
        parts = [f"t={t:6.2f}s" if isinstance(t, int | float) else "t=  wait"]
        for n in self.names:
            c = self.companions.get(n, {})
            d, clr = c.get("distance_to_goal_m"), c.get("min_clearance_m")
            parts.append(f"{n}: {c.get('state', '-'):<11} goal {metres(d)}"
                         f"  clearance {metres(clr)}")
        if "collisions" in self.world:
            parts.append(f"collisions {self.world['collisions']}")
        print("  ".join(parts), file=self.out, flush=True)

    def close(self) -> None:
        self.sub.close()


def follow(progress: Progress, sitl: subprocess.Popen[bytes],
           procs: dict[str, subprocess.Popen[bytes]], out: IO[str],
           start_timeout_s: float) -> None:
    """Poll until the world is done, a companion dies, or the engagement times out."""
    t0 = time.monotonic()
    while sitl.poll() is None:
        progress.poll()
        dead = [n for n, p in procs.items() if p.poll() is not None]
        if dead:
            print(f"companion(s) {dead} exited early; see their logs", file=out, flush=True)
            return
        if not progress.started and time.monotonic() - t0 > start_timeout_s:
            print("not every companion engaged in time; see the logs", file=out, flush=True)
            return
        if progress.done():
            return
        time.sleep(0.1)  # the poll period of the progress line, not a synchronisation
