"""The Ray runner: each job one Ray task, results through the object store to the driver.

:func:`ray_session` starts a local Ray instance (``num_cpus`` = workers, no dashboard, its
logs in a temporary folder, every server bound to 127.0.0.1: :func:`loopback_only`) or
connects to a cluster by address; a session already open in this process (a test's cluster)
is used as it is. Every worker gets single-threaded BLAS / OpenMP through the job's runtime
environment, so a job's bytes do not depend on where it runs.

:class:`RayRunner` keeps at most ``workers`` tasks in flight, each asking for the job's
``cpus`` / ``gpus``, and times each from submission to result (a task is submitted only
when a slot is free, so what is not job time is Ray's). Ray's own task retries are off
(``max_retries=0``): a task that raises or whose worker or node dies is resubmitted by the
driver, which counts it (failed / retried on the stage's bar).
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import ray
import ray._private.ray_constants as ray_constants

from onboard_agent.errors import UserError
from onboard_agent.jobs import (
    DEFAULT_MAX_RETRIES,
    SINGLE_THREAD_VARS,
    Count,
    JobFailed,
    OnResult,
    Outcome,
    StageProgress,
    call_job,
    environment,
)

LOCAL_HOST = "127.0.0.1"
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Set to 0 (with the driver's copy of the flag, read when Ray was imported), Ray gives its
node the loopback address and binds its servers to it; otherwise it takes the machine's
address and listens on every interface, whatever ``_node_ip_address`` says (ray 2.60)."""
WAIT_S = 0.5
"""Longest wait for a result before the driver looks again (s)."""


def runtime_env() -> dict[str, Any]:
    """The job-level runtime environment: single-threaded BLAS / OpenMP in every worker."""
    return {"env_vars": {v: "1" for v in SINGLE_THREAD_VARS}}


@contextmanager
def loopback_only() -> Iterator[None]:
    """Ray nodes started inside take 127.0.0.1 and listen on it alone (GCS, raylet, object
    manager, workers); the environment and Ray's flag are restored on exit."""
    saved_flag = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        with environment({LOOPBACK_ENV: "0"}):
            yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved_flag


@contextmanager
def ray_session(address: str | None, num_cpus: int | None) -> Iterator[None]:
    """Ray for one command (module docstring); shut down on exit if this started it."""
    if ray.is_initialized():
        yield
        return
    temp = None
    if address:
        ray.init(address=address, runtime_env=runtime_env(), log_to_driver=False,
                 logging_level=logging.WARNING)
    else:
        temp = tempfile.mkdtemp(prefix="bm-ray-")
        with loopback_only():
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False,
                     _temp_dir=temp, _node_ip_address=LOCAL_HOST, runtime_env=runtime_env(),
                     log_to_driver=False, logging_level=logging.WARNING)
    try:
        yield
    finally:
        ray.shutdown()
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)


def _task(fn: Callable[..., Any], args: tuple[Any, ...]) -> Outcome:
    node = ray.get_runtime_context().get_node_id()
    return call_job(fn, args, worker=f"{node[:8]}:{os.getpid()}")


_remote_task = ray.remote(_task)


@dataclass
class RayRunner:
    """Jobs as Ray tasks in the current session (module docstring); ``workers`` None = as
    many in flight as the cluster's CPUs."""

    workers_in_flight: int | None = None
    max_retries: int = DEFAULT_MAX_RETRIES
    show: bool = True

    @property
    def workers(self) -> int:
        """Jobs in flight at most."""
        if self.workers_in_flight is not None:
            return self.workers_in_flight
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    @property
    def gpus(self) -> float:
        """The cluster's GPUs (a task sees a GPU only when it asks for one)."""
        return float(ray.cluster_resources().get("GPU", 0.0))

    def run(self, stage: str, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            on_result: OnResult, count: Count | None = None, initial: int = 0,
            cpus: float = 1.0, gpus: float = 0.0) -> StageProgress:
        if args:
            _check_fits(stage, cpus, gpus)
        stats = StageProgress(stage, initial + len(args), initial, self.show, count is not None)
        task = _remote_task.options(num_cpus=cpus, num_gpus=gpus, max_retries=0,
                                    retry_exceptions=False, name=f"batmobility:{stage}")
        limit = max(1, self.workers)
        queue = deque(range(len(args)))
        attempts = [0] * len(args)
        pending: dict[Any, int] = {}
        submitted = [0.0] * len(args)
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    i = queue.popleft()
                    submitted[i] = time.perf_counter()
                    pending[task.remote(fn, args[i])] = i
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_S)
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        out: Outcome = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        attempts[i] += 1
                        if attempts[i] > self.max_retries:
                            cause = getattr(exc, "cause", None) or exc  # the job's own error
                            raise JobFailed(f"{stage}: job {i} {args[i]} failed "
                                            f"{attempts[i]} times, last: {cause!r}") from exc
                        stats.failure(will_retry=True)
                        queue.append(i)
                        continue
                    latency = time.perf_counter() - submitted[i]
                    on_result(i, out.result)
                    stats.finished(out, 1 if count is None else count(out.result), latency)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            stats.close()
        return stats


def _check_fits(stage: str, cpus: float, gpus: float) -> None:
    """A task that asks for more than any live node has would wait for ever: refuse it."""
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    most_cpus = max((r.get("CPU", 0.0) for r in nodes), default=0.0)
    most_gpus = max((r.get("GPU", 0.0) for r in nodes), default=0.0)
    if cpus > most_cpus or gpus > most_gpus:
        raise UserError(
            f"{stage}: each job asks for {cpus:g} CPUs and {gpus:g} GPUs, but the largest Ray "
            f"node has {most_cpus:g} CPUs and {most_gpus:g} GPUs, so no job could start; give "
            "the local instance more CPUs (--workers) or ask for fewer (--cpus)")
