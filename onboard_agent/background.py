"""Background threads, one implementation for the agent, the simulator and the ground station.

:class:`Background`: one named daemon thread running a loop until asked to stop. The loop
reads :attr:`Background.stopping` (a :class:`threading.Event`: ``while not
stopping.is_set()``, or ``clock.wait(stopping, period)``); :meth:`~Background.start` and
:meth:`~Background.stop` are idempotent, so an owner's ``start`` / ``close`` may be called
twice, and a restart after a stop runs a fresh thread. ``nice`` runs the thread above (< 0)
or below (> 0) the default priority; with ``report`` an exception that ends the loop, or a
priority the system refuses, is reported as ``report(level, text)`` instead of only logged.
With ``clock`` (a :class:`Threads`: the flight code's clock) the thread is started and joined
through it, so that a simulated clock can schedule it.

:class:`Worker`: a thread fed by a bounded queue that never blocks the producer.

No internal imports: any package may use it.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import deque
from collections.abc import Callable
from typing import Any, Generic, Protocol, TypeVar

T = TypeVar("T")
log = logging.getLogger(__name__)


Report = Callable[[str, str], None]
"""(level "warning" | "error", text) -> None."""


def set_nice(tid: int, nice: int) -> str | None:
    """Set one thread's nice value; the reason when the system refuses (never raises)."""
    try:
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    except OSError as exc:
        return (f"cannot set nice {nice} ({exc}); run with CAP_SYS_NICE or LimitNICE=-10 for "
                "the documented latency")
    return None


class Threads(Protocol):
    """What starts and joins a :class:`Background` thread (``onboard_agent.flight.clock``'s
    clocks have it)."""

    def start_thread(self, thread: threading.Thread) -> None: ...
    def join_thread(self, thread: threading.Thread, timeout_s: float | None) -> None: ...


class Background:
    """One named daemon thread running ``target(*args)``; see the module doc."""

    def __init__(self, name: str, target: Callable[..., Any], *args: Any,
                 join_timeout_s: float | None = 2.0, nice: int = 0,
                 report: Report | None = None, clock: Threads | None = None) -> None:
        self.name = name
        self.clock = clock
        self.stopping = threading.Event()
        self.join_timeout_s = join_timeout_s
        self.nice = nice
        self._report = report
        self._target = target
        self._args = args
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        """Started and not stopped (the thread may already have returned on its own)."""
        return self._thread is not None

    @property
    def alive(self) -> bool:
        """The thread is executing right now."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def native_id(self) -> int | None:
        """The OS thread id while running (for priorities and CPU pinning)."""
        return self._thread.native_id if self._thread is not None else None

    def start(self, *args: Any) -> bool:
        """Start the thread (``args`` replace the constructor's); False if already running."""
        if self._thread is not None:
            return False
        self.stopping.clear()
        target = self._target if not (self.nice or self._report) else self._guarded
        self._thread = threading.Thread(target=target, args=args or self._args,
                                        name=self.name, daemon=True)
        if self.clock is None:
            self._thread.start()
        else:
            self.clock.start_thread(self._thread)
        return True

    def _guarded(self, *args: Any) -> None:
        if self.nice:
            problem = set_nice(threading.get_native_id(), self.nice)
            if problem is not None and self._report is not None:
                self._report("warning", f"thread {self.name}: {problem}")
        try:
            self._target(*args)
        except Exception as exc:  # a thread must not die silently
            if self._report is None:
                raise
            log.exception("%s thread failed", self.name)
            self._report("error", f"{self.name} thread failed: {exc}")

    def stop(self, timeout_s: float | None = None) -> bool:
        """Ask the loop to stop and join it (``timeout_s`` None: the constructor's); True when
        no thread is left running. Called from the thread itself (a loop ending on its own) it
        asks and forgets the thread without joining, so the owner counts as stopped."""
        self.stopping.set()
        t = self._thread
        if t is None:
            return True
        if t is threading.current_thread():
            self._thread = None
            return False
        timeout = self.join_timeout_s if timeout_s is None else timeout_s
        if self.clock is None:
            t.join(timeout)
        else:
            self.clock.join_thread(t, timeout)
        self._thread = None
        return not t.is_alive()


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
        self._thread = Background(name, self._run)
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
        self._thread.stop(timeout_s)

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
