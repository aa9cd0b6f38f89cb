"""A background thread fed by a bounded queue that never blocks the producer."""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")
log = logging.getLogger(__name__)


class Worker(Generic[T]):
    """Runs ``handle(item)`` on its own thread for each offered item, in order.

    :meth:`offer` returns at once; when ``maxlen`` items are waiting, the oldest is dropped
    and counted in :attr:`dropped`. An exception in ``handle`` is logged, not fatal.
    """

    def __init__(self, name: str, handle: Callable[[T], None], maxlen: int = 1024) -> None:
        self.name = name
        self.dropped = 0
        self._handle = handle
        self._items: deque[T | _Barrier] = deque(maxlen=maxlen)
        self._cond = threading.Condition()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item: T) -> None:
        self._put(item)

    def _put(self, item: T | _Barrier) -> None:
        with self._cond:
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(item)
            self._cond.notify()

    def close(self, timeout_s: float = 5.0) -> None:
        """Finish the queued items, then stop the thread."""
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout_s)

    def drain(self, timeout_s: float = 5.0) -> bool:
        """Wait until every offered item has been handled (for shutdown and tests)."""
        barrier = _Barrier()
        self._put(barrier)
        return barrier.done.wait(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._closing:
                    self._cond.wait()
                if not self._items:
                    return
                item = self._items.popleft()
            if isinstance(item, _Barrier):
                item.done.set()
                continue
            try:
                self._handle(item)
            except Exception:
                log.exception("%s: handling %s failed", self.name, type(item).__name__)


class _Barrier:
    """Marks a point in the queue; set once everything before it was handled."""

    def __init__(self) -> None:
        self.done = threading.Event()
