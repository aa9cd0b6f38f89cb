"""Independent jobs: the runner contract, the local process pool, and the driver's progress.

A *stage* (a dataset split, a visibility measurement, a sweep, a flight evaluation) is a list
of independent jobs ``fn(*args)``. A :class:`JobRunner` runs them somewhere -- here in spawned
local processes (:class:`PoolRunner`), or as Ray tasks on one machine or a cluster
(``batmobility.scale``, which keeps Ray out of the agent's imports) -- and hands every result
to ``on_result(index, result)`` on the driver as it arrives, in any order. Whatever must be
placement-independent (seeds, file order) is derived from the job index by the caller, never
from the worker or the completion order.

A job that raises, or whose worker dies, is run again up to ``max_retries`` times; the stage
fails (:class:`JobFailed`) only when one job has failed ``max_retries + 1`` times. Results
already handed to ``on_result`` stay handed (a dataset's finished shards stay on disk).

:class:`StageProgress` is the driver's view: one bar per stage with jobs done / failed /
retried, and at the end the samples per second of each worker (samples over the seconds it
spent inside job functions) and of the stage (over its wall time). The same numbers give the
runner's overhead: the worker-seconds of the stage not spent inside job functions.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

from tqdm import tqdm

from onboard_agent.errors import UserError

SINGLE_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                      "NUMEXPR_NUM_THREADS")
DEFAULT_MAX_RETRIES = 3

OnResult = Callable[[int, Any], None]
Count = Callable[[Any], int]


class JobFailed(UserError):
    """A job failed on every attempt (its last error in the message)."""


@dataclass(frozen=True)
class Outcome:
    """What a worker sends back for one job: the result, the seconds spent in the job
    function, and who ran it (``host:pid``, or a Ray node and pid)."""

    result: Any
    seconds: float
    worker: str


def call_job(fn: Callable[..., Any], args: tuple[Any, ...], worker: str | None = None
             ) -> Outcome:
    """Run ``fn(*args)`` timed (the wrapper every runner executes in its workers)."""
    t0 = time.perf_counter()
    result = fn(*args)
    return Outcome(result, time.perf_counter() - t0,
                   worker or f"{socket.gethostname()}:{os.getpid()}")


@dataclass
class StageProgress:
    """Counts and timings of one stage; ``bar`` shows done / failed / retried live."""

    stage: str
    total: int
    initial: int = 0
    show: bool = True
    counted: bool = True
    """Jobs report a sample count (datasets); False: each job is one unit of its own (a
    flight, a model), and the summary gives seconds per job instead of samples per second."""
    done: int = 0
    failed: int = 0
    retried: int = 0
    busy_s: dict[str, float] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)
    wall_s: float = 0.0
    outside_s: float = 0.0
    """Submit-to-result seconds not spent in the job function, summed over jobs (runners
    that submit a job only when a worker is free: scheduling, transfers, waits)."""

    def __post_init__(self) -> None:
        self.bar = tqdm(total=self.total, initial=self.initial, desc=self.stage, unit="job",
                        disable=not self.show)
        self._postfix()

    def _postfix(self) -> None:
        self.bar.set_postfix_str(f"failed {self.failed}, retried {self.retried}")

    def finished(self, out: Outcome, samples: int, latency_s: float | None = None) -> None:
        """Count a finished job; ``latency_s`` = its submit-to-result time on the driver."""
        self.done += 1
        if latency_s is not None:
            self.outside_s += max(0.0, latency_s - out.seconds)
        self.busy_s[out.worker] = self.busy_s.get(out.worker, 0.0) + out.seconds
        self.samples[out.worker] = self.samples.get(out.worker, 0) + samples
        self.bar.update()
        self._postfix()

    def failure(self, will_retry: bool) -> None:
        self.failed += 1
        self.retried += int(will_retry)
        self._postfix()

    def close(self) -> None:
        self.wall_s = time.perf_counter() - self.started
        self.bar.close()

    @property
    def job_s(self) -> float:
        """Seconds spent inside job functions, all workers together."""
        return sum(self.busy_s.values())

    def summary(self) -> list[str]:
        """The end-of-stage lines: totals, then per worker samples/s (or s per job)."""
        n = sum(self.samples.values())
        head = (f"{self.stage}: {self.done} jobs done ({self.initial} already on disk), "
                f"{self.failed} failed, {self.retried} retried; ")
        if self.counted:
            lines = [head + f"{n} samples in {self.wall_s:.1f} s = "
                     f"{n / self.wall_s if self.wall_s else 0.0:.2f} samples/s"]
        else:
            lines = [head + f"{self.wall_s:.1f} s"]
        for w in sorted(self.busy_s):
            s, k = self.busy_s[w], self.samples[w]
            rate = (f"{k / s if s else 0.0:.2f} samples/s" if self.counted
                    else f"{s / k if k else 0.0:.1f} s per job")
            lines.append(f"  worker {w}: {k} {'samples' if self.counted else 'jobs'}, "
                         f"{s:.1f} s in jobs, {rate}")
        return lines


class JobRunner(Protocol):
    """Runs a stage's independent jobs (module docstring)."""

    @property
    def workers(self) -> int:
        """Jobs in flight at most."""
        ...

    @property
    def gpus(self) -> float:
        """GPUs a job may ask for (``run(gpus=...)``); 0 where the runner does not hand
        them out (a local pool's workers see the machine's GPUs as they are)."""
        ...

    def run(self, stage: str, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            on_result: OnResult, count: Count | None = None, initial: int = 0,
            cpus: float = 1.0, gpus: float = 0.0) -> StageProgress:
        """Run ``fn(*a)`` for every ``a`` of ``args``; ``on_result(i, result)`` on the driver
        for each, in completion order. ``count(result)`` = its samples (1 if None);
        ``initial`` = jobs of the stage already done before (for the bar); ``cpus`` /
        ``gpus`` = what one job needs. Returns the stage's progress, closed."""
        ...


def collect(runner: JobRunner, stage: str, fn: Callable[..., Any],
            args: Sequence[tuple[Any, ...]], count: Count | None = None, cpus: float = 1.0,
            gpus: float = 0.0, progress: Callable[[str], None] | None = print) -> list[Any]:
    """The results of ``fn(*a)`` for every ``a`` of ``args``, in job order."""
    out: list[Any] = [None] * len(args)

    def keep(i: int, result: Any) -> None:
        out[i] = result

    stats = runner.run(stage, fn, args, keep, count, cpus=cpus, gpus=gpus)
    if progress is not None:
        for line in stats.summary():
            progress(line)
    return out


@contextmanager
def environment(values: dict[str, str]) -> Iterator[None]:
    """Within: these environment variables set (processes spawned inherit them); each is
    restored, or removed, on exit."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, val in saved.items():
            if val is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = val


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """Within: processes spawned get single-threaded BLAS / OpenMP, so their results do not
    depend on the number of workers (threaded BLAS sums in a different order)."""
    with environment({v: "1" for v in SINGLE_THREAD_VARS}):
        yield


@dataclass
class PoolRunner:
    """Jobs in spawned local processes with single-threaded BLAS (the runner when Ray is not
    installed): ``workers`` CPUs, so ``workers // cpus`` jobs at once (at least one); ``gpus``
    is not handed out. A worker that dies breaks the pool; the pool is started again and the
    jobs that were in flight are retried."""

    workers: int = 2
    max_retries: int = DEFAULT_MAX_RETRIES
    show: bool = True
    gpus: float = 0.0

    def run(self, stage: str, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            on_result: OnResult, count: Count | None = None, initial: int = 0,
            cpus: float = 1.0, gpus: float = 0.0) -> StageProgress:
        stats = StageProgress(stage, initial + len(args), initial, self.show, count is not None)
        attempts = [0] * len(args)
        todo = list(range(len(args)))
        slots = max(1, int(self.workers // max(cpus, 1e-9)))
        try:
            while todo:
                todo = self._round(fn, args, todo, attempts, on_result, count, stats, slots)
        finally:
            stats.close()
        return stats

    def _round(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], todo: list[int],
               attempts: list[int], on_result: OnResult, count: Count | None,
               stats: StageProgress, slots: int) -> list[int]:
        """One pool's life: run ``todo`` until done or the pool breaks; returns the jobs
        still to run."""
        again: list[int] = []
        # the executor starts its processes on demand: the environment must hold throughout
        with single_thread_blas(), cf.ProcessPoolExecutor(
                max(1, min(slots, len(todo))), mp_context=mp.get_context("spawn")) as pool:
            pending = {pool.submit(call_job, fn, args[i]): i for i in todo}
            try:
                for fut in cf.as_completed(pending):
                    i = pending[fut]
                    try:
                        out = fut.result()
                    except Exception as exc:
                        attempts[i] += 1
                        if attempts[i] > self.max_retries:
                            raise JobFailed(f"{stats.stage}: job {i} {args[i]} failed "
                                            f"{attempts[i]} times, last: {exc!r}") from exc
                        stats.failure(will_retry=True)
                        again.append(i)  # a dead worker fails every job in flight: all retry
                        continue
                    on_result(i, out.result)
                    stats.finished(out, 1 if count is None else count(out.result))
            finally:
                for fut in pending:
                    fut.cancel()
        return sorted(again)
