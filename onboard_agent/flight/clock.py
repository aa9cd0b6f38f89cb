"""Clocks for the flight code and the simulated PX4.

Every timer in ``flight/`` and ``sim/vehicle.py`` (heartbeat period, link timeouts, setpoint
rate, mission step durations, failsafe delays) reads a :class:`Clock`, and every thread of
theirs is started and joined through it (:class:`~onboard_agent.background.Background`'s
``clock``). :class:`WallClock` is real time; :class:`ScaledClock` runs ``scale`` times
faster than the wall clock so that tests fly whole missions over real UDP in a fraction of
their flight time; :class:`LockstepClock` is simulated time with a strict scheduler (one
thread runs at a time, in a fixed order), so that a simulated flight is the same flight
every time. Both sides of a link must share one clock object (they do when the simulator
runs in the same process).
"""

from __future__ import annotations

import heapq
import threading
import time
from dataclasses import dataclass, field


class Clock:
    """Real time: seconds from ``time.monotonic`` and a plain sleep."""

    scale: float = 1.0

    def now(self) -> float:
        """Seconds on this clock (monotonic, arbitrary origin)."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` of clock time."""
        if seconds > 0:
            time.sleep(seconds / self.scale)

    def wait(self, event: threading.Event, seconds: float) -> bool:
        """Wait for ``event`` at most ``seconds`` of clock time; True when it was set."""
        return event.wait(max(0.0, seconds) / self.scale)

    def wait_cv(self, cv: threading.Condition, seconds: float) -> None:
        """Wait on ``cv`` (held by the caller) for a notify, at most ``seconds`` of clock
        time; the caller re-checks its predicate (a spurious return is allowed)."""
        cv.wait(max(0.0, seconds) / self.scale)

    def start_thread(self, thread: threading.Thread) -> None:
        """Start ``thread`` (a thread that reads this clock)."""
        thread.start()

    def join_thread(self, thread: threading.Thread, timeout_s: float | None) -> None:
        """Join ``thread``, at most ``timeout_s`` real seconds (None: for ever)."""
        thread.join(timeout_s)


class WallClock(Clock):
    """The real-time clock used in flight."""


class ScaledClock(Clock):
    """A clock that runs ``scale`` times faster than real time (``scale`` >= 1)."""

    def __init__(self, scale: float) -> None:
        if not scale >= 1.0 or scale > 100.0:
            raise ValueError(f"clock scale {scale!r}: must be within [1, 100]")
        self.scale = float(scale)
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.scale


LOCKSTEP_CV_POLL_S = 0.001
"""A wait on a condition (telemetry, COMMAND_ACK, parameter) under :class:`LockstepClock`
re-checks its predicate every this many simulated seconds (it cannot see the notify)."""


@dataclass(order=True)
class _Parked:
    wake_t: float
    seq: int
    event: threading.Event | None = field(compare=False)
    go: threading.Event = field(compare=False, default_factory=threading.Event)


class LockstepClock(Clock):
    """Simulated time (from 0 s) with a strict scheduler of the threads that read it.

    The thread that creates the clock and every thread started with :meth:`start_thread`
    (a *member*) run one at a time: a member runs until it sleeps or waits on this clock,
    then the next one runs: the member whose awaited event is set (in the order they began
    waiting), else the one that wakes earliest (ties in the order they began waiting), and
    the simulated time jumps to its wake time. Nothing else advances time, so a flight
    depends only on its inputs and seeds, not on the computer, and runs as fast as the CPU
    allows. A member must block only through this clock (a lock held across a wait would
    stall the flight). :meth:`release` ends the lockstep: from then on the clock is real
    time continuing from the simulated time, for shutting the threads down.
    """

    def __init__(self) -> None:
        self._t = 0.0
        self._lock = threading.Lock()
        self._parked: list[_Parked] = []
        self._seq = 0
        self._local = threading.local()
        self._local.member = True
        self._done: dict[threading.Thread, threading.Event] = {}  # set when a body returned
        self._released_at: float | None = None

    # ---- time -------------------------------------------------------------------------
    def now(self) -> float:
        released = self._released_at
        if released is None:
            return self._t
        return self._t + time.monotonic() - released

    @property
    def released(self) -> bool:
        return self._released_at is not None

    def _member(self) -> bool:
        if self._released_at is not None:
            return False
        if not getattr(self._local, "member", False):
            raise RuntimeError(f"thread {threading.current_thread().name!r} reads a lockstep "
                               "clock but was not started by it (LockstepClock.start_thread)")
        return True

    def sleep(self, seconds: float) -> None:
        if seconds <= 0:
            return
        if not self._member():
            time.sleep(seconds)
            return
        self._park(self._t + seconds, None)

    def wait(self, event: threading.Event, seconds: float) -> bool:
        if event.is_set():
            return True
        if not self._member():
            return event.wait(max(0.0, seconds))
        self._park(self._t + max(0.0, seconds), event)
        return event.is_set()

    def wait_cv(self, cv: threading.Condition, seconds: float) -> None:
        if not self._member():
            cv.wait(max(0.0, seconds))
            return
        cv.release()
        try:
            self._park(self._t + min(max(0.0, seconds), LOCKSTEP_CV_POLL_S), None)
        finally:
            cv.acquire()

    # ---- threads ----------------------------------------------------------------------
    def start_thread(self, thread: threading.Thread) -> None:
        """Make ``thread`` a member, runnable now (after the caller's next wait), and start
        it; it runs only when scheduled."""
        if not self._member():
            thread.start()
            return
        with self._lock:
            rec = self._enqueue(self._t, None)
            done = self._done[thread] = threading.Event()
        body = thread.run

        def run() -> None:
            rec.go.wait()
            self._local.member = True
            try:
                body()
            finally:
                with self._lock:
                    done.set()
                    self._local.member = False
                    self._dispatch()

        thread.run = run  # type: ignore[method-assign]
        thread.start()

    def join_thread(self, thread: threading.Thread, timeout_s: float | None) -> None:
        """Wait (simulated time, at most ``timeout_s``) until a member's body has returned."""
        done = self._done.get(thread)
        if done is None or not self._member():
            thread.join(timeout_s)
            return
        self.wait(done, timeout_s if timeout_s is not None else float("inf"))

    def release(self) -> None:
        """End the lockstep: every member runs free, the clock continues in real time."""
        with self._lock:
            if self._released_at is not None:
                return
            self._released_at = time.monotonic()
            for rec in self._parked:
                rec.go.set()
            self._parked.clear()

    # ---- scheduler --------------------------------------------------------------------
    def _enqueue(self, wake_t: float, event: threading.Event | None) -> _Parked:
        self._seq += 1
        rec = _Parked(wake_t, self._seq, event)
        heapq.heappush(self._parked, rec)
        return rec

    def _park(self, wake_t: float, event: threading.Event | None) -> None:
        with self._lock:
            if self._released_at is not None:
                return
            rec = self._enqueue(wake_t, event)
            self._dispatch()
        rec.go.wait()

    def _dispatch(self) -> None:
        """Hand the turn to the next member (the lock is held)."""
        if self._released_at is not None or not self._parked:
            return
        woken = [r for r in self._parked if r.event is not None and r.event.is_set()]
        if woken:
            rec = min(woken, key=lambda r: r.seq)
            self._parked.remove(rec)
            heapq.heapify(self._parked)
        else:
            rec = heapq.heappop(self._parked)
            self._t = max(self._t, rec.wake_t)
        rec.go.set()
