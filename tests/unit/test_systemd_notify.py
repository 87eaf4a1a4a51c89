"""The systemd notify protocol against a fake notify socket: a real AF_UNIX datagram socket
the test binds, as systemd does (sd_notify(3)). READY after start-up, STATUS with the
engagement state, WATCHDOG=1 every half period while the loop meets its deadlines, none
while it is late, and none at all once the loop stalls: within one watchdog period of the
stall the pings have stopped."""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fake_systemd import FakeSystemd

from apf_mav.ops.systemd import Notifier, notify_address, watchdog_period_s

pytestmark = pytest.mark.unit

WATCHDOG_S = 0.4  # the period systemd would give (WatchdogSec); pings every 0.2 s


@pytest.fixture
def systemd() -> Iterator[FakeSystemd]:
    with FakeSystemd.in_temp_dir(WATCHDOG_S) as fake:
        yield fake


class Loop:
    """A control loop in a thread that calls ``notifier.tick`` every ``period_s``; it can
    be made late (deadline missed) or stalled (blocked, no tick at all)."""

    def __init__(self, notifier: Notifier, period_s: float = 0.02) -> None:
        self.notifier = notifier
        self.period_s = period_s
        self.late = False
        self.running = threading.Event()  # cleared = stalled
        self.running.set()
        self.stalled_at: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.running.wait()
            self.notifier.tick(met_deadline=not self.late, state="ENGAGED")
            self._stop.wait(self.period_s)

    def stall(self) -> None:
        self.stalled_at = time.monotonic()
        self.running.clear()

    def close(self) -> None:
        self._stop.set()
        self.running.set()
        self._thread.join(5)


def test_environment_parsing() -> None:
    assert notify_address({}) is None
    assert notify_address({"NOTIFY_SOCKET": "/run/systemd/notify"}) == "/run/systemd/notify"
    assert notify_address({"NOTIFY_SOCKET": "@abstract"}) == "\0abstract"
    assert watchdog_period_s({"WATCHDOG_USEC": "2000000"}, pid=7) == 2.0
    assert watchdog_period_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "7"}, pid=7) == 2.0
    assert watchdog_period_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "8"}, pid=7) is None
    assert watchdog_period_s({"WATCHDOG_USEC": "0"}, pid=7) is None
    assert watchdog_period_s({}, pid=7) is None


def test_outside_systemd_everything_is_a_no_op() -> None:
    n = Notifier(environ={})
    assert not n.enabled
    n.ready("IDLE")
    n.tick(True, "IDLE")
    n.stopping()
    assert n.sent == 0


def test_ready_then_status_on_state_changes(systemd: FakeSystemd) -> None:
    n = Notifier(environ=systemd.env(watchdog=False))
    n.ready("WAIT_AUTOPILOT")
    _, fields = systemd.recv(2.0) or (0.0, [])
    assert fields == ["READY=1", "STATUS=WAIT_AUTOPILOT"]
    n.tick(True, "WAIT_AUTOPILOT")  # unchanged: nothing sent
    n.tick(True, "ENGAGED")
    assert systemd.recv(2.0) is not None and n.sent == 2
    n.stopping()
    msg = systemd.recv(2.0)
    assert msg is not None and msg[1][0] == "STOPPING=1"
    n.close()


def test_watchdog_pings_while_healthy_and_stop_within_one_period_of_a_stall(
        systemd: FakeSystemd) -> None:
    n = Notifier(environ=systemd.env(pid=os.getpid()))
    assert n.watchdog_s == WATCHDOG_S and n.ping_interval_s == WATCHDOG_S / 2
    n.ready("ENGAGED")
    systemd.wait_for("READY=1", 2.0)
    loop = Loop(n)
    try:
        # healthy: pings keep coming, each within one watchdog period of the previous
        last = systemd.wait_for("WATCHDOG=1", 2.0)
        for _ in range(4):
            t = systemd.wait_for("WATCHDOG=1", 2.0)
            assert t - last < WATCHDOG_S
            last = t
        loop.stall()
        stalled_at = loop.stalled_at
        assert stalled_at is not None
        # at most the ping already on its way; then nothing for a whole period
        msg = systemd.recv(WATCHDOG_S)
        if msg is not None:
            assert msg[0] - stalled_at < n.ping_interval_s, msg
            msg = systemd.recv(WATCHDOG_S)
        assert msg is None, f"a ping {msg[0] - stalled_at:.3f} s after the stall"
        # the loop resumes (systemd would have restarted it by now): pings resume
        loop.running.set()
        systemd.wait_for("WATCHDOG=1", 2.0)
    finally:
        loop.close()
        n.close()


def test_a_loop_that_misses_its_deadlines_sends_no_pings(systemd: FakeSystemd) -> None:
    n = Notifier(environ=systemd.env(pid=os.getpid()))
    n.ready("ENGAGED")
    systemd.wait_for("READY=1", 2.0)
    loop = Loop(n)
    try:
        systemd.wait_for("WATCHDOG=1", 2.0)
        loop.late = True
        late_at = time.monotonic()
        msg = systemd.recv(WATCHDOG_S)
        if msg is not None:  # one tick may have been on its way
            assert msg[0] - late_at < n.ping_interval_s
            msg = systemd.recv(WATCHDOG_S)
        assert msg is None
        loop.late = False
        systemd.wait_for("WATCHDOG=1", 2.0)
    finally:
        loop.close()
        n.close()


def test_abstract_socket_address(tmp_path: Path) -> None:
    name = f"apf-mav-test-{os.getpid()}-{time.monotonic_ns()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(2.0)
        n = Notifier(environ={"NOTIFY_SOCKET": "@" + name})
        n.ready("IDLE")
        assert sock.recv(4096) == b"READY=1\nSTATUS=IDLE"
        n.close()


def test_a_socket_that_is_gone_is_logged_once_and_never_raises(tmp_path: Path,
                                                               caplog: pytest.LogCaptureFixture,
                                                               ) -> None:
    n = Notifier(environ={"NOTIFY_SOCKET": str(tmp_path / "nobody-listens.sock")})
    n.ready("IDLE")
    n.tick(True, "ENGAGED")
    n.stopping()
    assert n.sent == 0
    assert sum("notify socket" in r.message for r in caplog.records) == 1
    n.close()
