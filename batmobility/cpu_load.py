"""Busy processes beside a real-time flight: a loaded companion computer, for evaluations.

A companion computer rarely runs the agent alone (a mapper, a video encoder, a logger share
its cores). :class:`CpuLoad` starts ``processes`` plain Python processes that spin at the
default priority for as long as the ``with`` block lasts, so that the agent's threads (and
the simulated world's, in the demo) compete for the CPU as they would there: frames come
late, the adaptive profile policy reads it (``late_fraction``) and can back off. Only for
real-time flights: a lockstep flight's simulated time does not see the computer.
"""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing.synchronize import Event
from types import TracebackType

SPIN_CHUNK = 200_000
"""Loop iterations between two looks at the stop event (a few ms of CPU)."""


def _spin(stop: Event) -> None:
    while not stop.is_set():
        for _ in range(SPIN_CHUNK):
            pass


class CpuLoad:
    """``with CpuLoad(n):`` runs ``n`` busy processes (0: none) until the block ends."""

    def __init__(self, processes: int) -> None:
        if processes < 0:
            raise ValueError(f"processes must be >= 0, got {processes}")
        self.processes = processes
        self._stop: Event | None = None  # made on entry, only when there are processes
        self._procs: list[mp.process.BaseProcess] = []

    @property
    def pids(self) -> list[int]:
        """Process ids of the running busy processes."""
        return [p.pid for p in self._procs if p.pid is not None]

    def __enter__(self) -> CpuLoad:
        if not self.processes:
            return self
        ctx = mp.get_context("spawn")  # no fork of a process with running threads
        self._stop = ctx.Event()
        for i in range(self.processes):
            p = ctx.Process(target=_spin, args=(self._stop,), name=f"cpu-load-{i}",
                            daemon=True)
            p.start()
            self._procs.append(p)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._stop is not None:
            self._stop.set()
        for p in self._procs:
            p.join(5.0)
            if p.is_alive():
                p.terminate()
                p.join(1.0)
        self._procs.clear()
