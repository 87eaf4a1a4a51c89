"""A fake systemd notify socket for tests: a real AF_UNIX datagram socket the test binds,
as systemd binds ``$NOTIFY_SOCKET`` (sd_notify(3))."""

from __future__ import annotations

import socket
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class FakeSystemd:
    """The receiving end of ``$NOTIFY_SOCKET``: every datagram with its arrival time."""

    def __init__(self, path: Path, watchdog_s: float) -> None:
        self.path = path
        self.watchdog_s = watchdog_s
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))

    @classmethod
    @contextmanager
    def in_temp_dir(cls, watchdog_s: float) -> Iterator[FakeSystemd]:
        """In a short temporary folder (an AF_UNIX path has at most 107 bytes)."""
        with tempfile.TemporaryDirectory(prefix="sd-") as folder:
            fake = cls(Path(folder) / "notify", watchdog_s)
            try:
                yield fake
            finally:
                fake.close()

    def env(self, watchdog: bool = True, pid: int | None = None) -> dict[str, str]:
        """``NOTIFY_SOCKET`` (and ``WATCHDOG_USEC``/``WATCHDOG_PID`` with ``watchdog``)."""
        env = {"NOTIFY_SOCKET": str(self.path)}
        if watchdog:
            env["WATCHDOG_USEC"] = str(int(self.watchdog_s * 1e6))
            if pid is not None:
                env["WATCHDOG_PID"] = str(pid)
        return env

    def recv(self, timeout_s: float) -> tuple[float, list[str]] | None:
        """The next message (arrival time, its KEY=value fields), or None after timeout."""
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(4096)
        except TimeoutError:
            return None
        return time.monotonic(), data.decode().split("\n")

    def wait_for(self, field: str, timeout_s: float) -> float:
        """Receive until a message carries ``field``; its arrival time."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.recv(left)
            if msg is not None and field in msg[1]:
                return msg[0]
        raise AssertionError(f"no {field} within {timeout_s} s")

    def close(self) -> None:
        self.sock.close()
