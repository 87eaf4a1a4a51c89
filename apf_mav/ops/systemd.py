"""systemd's notify protocol (sd_notify(3)) and its watchdog, in a few lines of socket code.

With ``Type=notify`` systemd passes ``$NOTIFY_SOCKET`` (a path, or ``@name`` for an
abstract socket) and, with ``WatchdogSec=``, ``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``).
The daemon sends newline-separated ``KEY=value`` datagrams there:

- ``READY=1`` once start-up is done (the MAVLink link and the Zenoh session are open):
  systemd then considers the unit started and arms the watchdog;
- ``WATCHDOG=1`` every half watchdog period, **only while the control loop meets its
  deadlines**: the pings come from the loop itself (:meth:`Notifier.tick`, once per tick),
  never from a thread of their own, so a hung or persistently late loop stops pinging and
  systemd kills it (``WatchdogSignal=``, SIGABRT) and restarts it
  (``Restart=on-watchdog`` / ``on-failure``);
- ``STATUS=<text>`` (shown by ``systemctl status``): the engagement state, sent when it
  changes;
- ``STOPPING=1`` when the shutdown begins.

Outside systemd (no ``$NOTIFY_SOCKET``) every call is a cheap no-op. The socket is opened
once; a send that fails is logged once and never raises into the loop. No dependency:
``sdnotify`` (the usual package) is unmaintained since 2017 and hides every error.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


def notify_address(environ: Mapping[str, str]) -> str | None:
    """The socket address in ``$NOTIFY_SOCKET`` (``@name`` -> the abstract ``\\0name``)."""
    addr = environ.get("NOTIFY_SOCKET", "")
    if not addr:
        return None
    return "\0" + addr[1:] if addr.startswith("@") else addr


def watchdog_period_s(environ: Mapping[str, str], pid: int) -> float | None:
    """The watchdog period from ``$WATCHDOG_USEC``, or None when the watchdog is off or
    meant for another process (``$WATCHDOG_PID``, sd_watchdog_enabled(3))."""
    usec = environ.get("WATCHDOG_USEC", "")
    if not usec.isdigit() or int(usec) == 0:
        return None
    owner = environ.get("WATCHDOG_PID", "")
    if owner and (not owner.isdigit() or int(owner) != pid):
        return None
    return int(usec) / 1e6


class Notifier:
    """The daemon's side of the notify protocol.

    Parameters
    ----------
    environ : mapping, optional
        Where ``NOTIFY_SOCKET`` / ``WATCHDOG_USEC`` / ``WATCHDOG_PID`` are read
        (default ``os.environ``).
    clock : callable
        Monotonic seconds (``time.monotonic``).
    """

    def __init__(self, environ: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        env = os.environ if environ is None else environ
        self.address = notify_address(env)
        self.watchdog_s = watchdog_period_s(env, os.getpid()) if self.address else None
        # ping every half period (sd_watchdog_enabled(3))
        self.ping_interval_s = self.watchdog_s / 2 if self.watchdog_s else None
        self._clock = clock
        self._sock: socket.socket | None = None
        self._last_ping_s: float | None = None
        self._status: str | None = None
        self._late = False
        self._failed = False
        self.sent = 0

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` (``"READY=1"``, ``"STATUS=..."``) as one datagram; True if sent."""
        if self.address is None or self._failed:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX,
                                           socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto("\n".join(fields).encode(), self.address)
        except OSError as exc:
            self._failed = True  # log once; systemd will notice the missing pings itself
            log.error("systemd notify socket %r: %s; no more notifications",
                      self.address, exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str) -> None:
        """Start-up is done: ``READY=1`` with a status line; the watchdog clock starts."""
        self._status = status
        self.notify("READY=1", f"STATUS={status}")
        self._last_ping_s = self._clock()
        if self.watchdog_s is not None:
            log.info("systemd watchdog %.1f s: pinging every %.2f s while the loop keeps "
                     "its deadlines", self.watchdog_s, self.ping_interval_s or 0.0)

    def tick(self, met_deadline: bool, state: str) -> None:
        """Once per loop tick: ``met_deadline`` = this tick ended before the next one was
        due; ``state`` = the engagement state (``STATUS=`` when it changes). Pings the
        watchdog when due and only if the deadline was met."""
        if self.address is None:
            return
        if state != self._status:
            self._status = state
            self.notify(f"STATUS={state}")
        if not met_deadline:
            if not self._late:
                log.warning("loop missed its deadline: watchdog pings held back")
            self._late = True
            return
        if self._late:
            log.info("loop back on its deadlines: watchdog pings resume")
            self._late = False
        if self.ping_interval_s is None:
            return
        now = self._clock()
        if self._last_ping_s is None or now - self._last_ping_s >= self.ping_interval_s:
            self.notify("WATCHDOG=1")
            self._last_ping_s = now

    def stopping(self, status: str = "stopping") -> None:
        """The shutdown begins (``STOPPING=1``)."""
        self.notify("STOPPING=1", f"STATUS={status}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
