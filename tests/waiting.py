"""Waiting on conditions, not time: what the integration and e2e tests synchronise on.

:class:`Feed` collects items from another thread (a Zenoh callback, a socket reader) and
wakes waiters on every new one, so a test waits exactly until what it expects has
arrived, however busy the machine is, and fails with the last items seen when the
deadline passes. :func:`zenoh_feed` subscribes a Feed to a key expression (the callback
only appends under a lock: it never blocks Zenoh's thread).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class Feed(Generic[T]):
    """A thread-safe list that waiters can block on."""

    def __init__(self) -> None:
        self._items: list[T] = []
        self._cond = threading.Condition()

    def put(self, item: T) -> None:
        with self._cond:
            self._items.append(item)
            self._cond.notify_all()

    def extend(self, items: list[T]) -> None:
        if items:
            with self._cond:
                self._items.extend(items)
                self._cond.notify_all()

    def items(self) -> list[T]:
        with self._cond:
            return list(self._items)

    def last(self) -> T | None:
        with self._cond:
            return self._items[-1] if self._items else None

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    def wait_for(self, pred: Callable[[T], bool], timeout_s: float, what: str = "item",
                 after: int = 0) -> T:
        """The first item (from index ``after`` on) satisfying ``pred``; AssertionError
        naming ``what`` and the last item if none arrives within ``timeout_s``."""
        found: list[T] = []

        def match() -> bool:
            found[:] = [x for x in self._items[after:] if pred(x)][:1]
            return bool(found)

        with self._cond:
            if not self._cond.wait_for(match, timeout=timeout_s):
                last = self._items[-1] if self._items else None
                raise AssertionError(f"no {what} within {timeout_s} s; last: {last}")
            return found[0]


def wait_until(pred: Callable[[], bool], timeout_s: float, what: str,
               poll_s: float = 0.01) -> None:
    """Poll ``pred`` (for state with no event to wait on, e.g. a process's exit) until it
    holds; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    gate = threading.Event()
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        gate.wait(poll_s)


@contextmanager
def zenoh_feed(session: Any, key: str,
               decode: Callable[[bytes], Any] = lambda b: b) -> Iterator[Feed[Any]]:
    """A :class:`Feed` of ``decode(payload)`` for every sample on ``key``."""
    feed: Feed[Any] = Feed()
    sub = session.declare_subscriber(key, lambda s: feed.put(decode(s.payload.to_bytes())))
    try:
        yield feed
    finally:
        sub.undeclare()
