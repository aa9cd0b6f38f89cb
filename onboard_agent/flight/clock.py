"""Clocks for the flight code and the simulated PX4.

Every timer in ``flight/`` and ``sim/vehicle.py`` (heartbeat period, link timeouts, setpoint
rate, mission step durations, failsafe delays) reads a :class:`Clock`. :class:`WallClock`
is real time; :class:`ScaledClock` runs ``scale`` times faster than the wall clock so that
tests fly whole missions over real UDP in a fraction of their flight time. Both sides of a
link must share one clock object (they do when the simulator runs in the same process).
"""

from __future__ import annotations

import threading
import time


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
