"""COMMAND_LONG with retries, for the pymavlink backend.

No ACK within ``timeout_s`` -> resent with ``confirmation`` + 1, up to ``retries`` times
(0.5 s, 3: MAVSDK's figures), then a result with ``result=None`` ("no ACK").
IN_PROGRESS stops the resends and waits up to ``in_progress_timeout_s`` for the final
ACK. One outstanding command per command id: sending the same id again supersedes the
first (its future resolves with ``result=None``, "superseded"), so a hold request is never
queued behind a stuck mode change. The receive thread calls :meth:`CommandTracker.poll`
(every 50 ms at most) and :meth:`CommandTracker.on_ack`; futures resolve outside the
lock, so a done-callback may issue a new command (keep callbacks short: they run on the
receive thread).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

from apf_mav.io.mavlink.protocol import MavResult
from apf_mav.io.mavlink.types import CommandResult

SendCommand = Callable[[int, int, tuple[float, ...]], None]  # (command, confirmation, params)


@dataclass(slots=True)
class _Pending:
    command: int
    params: tuple[float, ...]
    future: Future[CommandResult]
    started_s: float
    deadline_s: float
    attempts: int = 1
    in_progress: bool = False


class CommandTracker:
    """Outstanding commands, one per command id (see the module docstring)."""

    def __init__(self, send: SendCommand, timeout_s: float, retries: int,
                 in_progress_timeout_s: float) -> None:
        self._send = send
        self._timeout_s = timeout_s
        self._retries = retries
        self._in_progress_timeout_s = in_progress_timeout_s
        self._lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self.timeouts = 0

    def submit(self, command: int, params: tuple[float, ...]) -> Future[CommandResult]:
        now = time.monotonic()
        fut: Future[CommandResult] = Future()
        with self._lock:
            old = self._pending.pop(command, None)
            self._pending[command] = _Pending(command, params, fut, now, now + self._timeout_s)
            self._send(command, 0, params)
        if old is not None:
            _resolve(old, None, "superseded by the same command sent again")
        return fut

    def on_ack(self, command: int, result: int) -> None:
        with self._lock:
            p = self._pending.get(command)
            if p is None:
                return
            if result == MavResult.IN_PROGRESS:
                p.in_progress = True
                p.deadline_s = time.monotonic() + self._in_progress_timeout_s
                return
            del self._pending[command]
        _resolve(p, result, "")

    def poll(self) -> None:
        """Resend what timed out, give up after the retries (call often)."""
        now = time.monotonic()
        done: list[_Pending] = []
        with self._lock:
            for cmd, p in list(self._pending.items()):
                if now < p.deadline_s:
                    continue
                if p.in_progress or p.attempts > self._retries:
                    del self._pending[cmd]
                    done.append(p)
                    continue
                self._send(cmd, p.attempts, p.params)  # confirmation = resend count
                p.attempts += 1
                p.deadline_s = now + self._timeout_s
            self.timeouts += len(done)
        for p in done:
            what = "no final ACK after IN_PROGRESS" if p.in_progress else "no ACK"
            _resolve(p, None, f"{what} within {now - p.started_s:.2f} s "
                              f"({p.attempts} attempt(s))")

    def close(self) -> None:
        with self._lock:
            pending = list(self._pending.values())
            self._pending.clear()
        for p in pending:
            _resolve(p, None, "link closed")


def _resolve(p: _Pending, result: int | None, detail: str) -> None:
    if not p.future.done():
        p.future.set_result(CommandResult(p.command, result, p.attempts,
                                          time.monotonic() - p.started_s, detail))
