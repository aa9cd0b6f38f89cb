"""Dataset throughput on Ray (run by ``batmobility bench scale``): samples per second of the
same flow jobs with 1 and 2 local workers and on a simulated cluster of 1-CPU nodes, and
Ray's overhead per task. Prints JSON.

Every placement first runs one warm-up job per worker (imports, numba's cached kernels),
then the timed jobs ``0 .. jobs - 1`` of one seed (the same work in every placement).
Two overheads per task, as shares of the mean job time: *in Ray* = submit-to-result time on
the driver minus the job function's own time (scheduling, moving arguments and results; a
task is submitted only when a worker is free, so no queueing is in it), and *idle* =
(workers x wall time - seconds inside the job functions) / jobs, which adds the workers
waiting at the end of the stage (fewer jobs than a multiple of the workers, unequal jobs).
The machine's load average is logged beside each placement: on a loaded machine the ratios
mean little.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any

from batmobility.scale import open_runner
from batmobility.scale.local_cluster import simulated_cluster
from onboard_agent.jobs import StageProgress
from onboard_agent.sim.datasets.dataset import run_job

WARMUP_JOB0 = 10_000
"""Warm-up jobs use indices from here (never timed, never equal to a timed job)."""


def _samples(arrays: dict[str, Any]) -> int:
    return int(arrays["heatmaps"].shape[0])


def _discard(_i: int, _result: Any) -> None:
    return None


@contextmanager
def _local() -> Iterator[None]:
    yield None


def placement(name: str, address: Callable[[], AbstractContextManager[Any]], workers: int,
              profile: str, seed: int, jobs: int) -> dict[str, Any]:
    """Warm up, then time ``jobs`` flow jobs on one placement; its numbers (module doc)."""
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    with address() as addr, open_runner(addr, workers, show=False) as runner:
        start_s = time.perf_counter() - t0
        warm = [("flow", profile, seed, "train", WARMUP_JOB0 + k) for k in range(workers)]
        runner.run(f"{name} warm-up", run_job, warm, _discard, _samples)
        args = [("flow", profile, seed, "train", j) for j in range(jobs)]
        stats: StageProgress = runner.run(name, run_job, args, _discard, _samples)
    n = sum(stats.samples.values())
    overhead_s = (workers * stats.wall_s - stats.job_s) / jobs
    in_ray_s = stats.outside_s / jobs
    mean_job_s = stats.job_s / jobs
    return {
        "placement": name, "workers": workers, "jobs": jobs, "samples": n,
        "wall_s": stats.wall_s, "samples_per_s": n / stats.wall_s,
        "job_s_mean": mean_job_s, "overhead_per_task_s": overhead_s,
        "overhead_pct": 100.0 * overhead_s / mean_job_s, "ray_start_s": start_s,
        "in_ray_per_task_s": in_ray_s, "in_ray_pct": 100.0 * in_ray_s / mean_job_s,
        "per_worker": {w: {"samples": stats.samples[w], "job_s": stats.busy_s[w]}
                       for w in sorted(stats.busy_s)},
        "load_before": load_before, "load_after": os.getloadavg(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="40hz")
    ap.add_argument("--jobs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nodes", type=int, default=2)
    a = ap.parse_args()
    out = [
        placement("local 1 worker", _local, 1, a.profile, a.seed, a.jobs),
        placement("local 2 workers", _local, 2, a.profile, a.seed, a.jobs),
        placement(f"cluster {a.nodes} nodes x 1 CPU", lambda: simulated_cluster(a.nodes, 1),
                  a.nodes, a.profile, a.seed, a.jobs),
    ]
    base = out[0]["samples_per_s"]
    for r in out:
        r["speedup_vs_1"] = r["samples_per_s"] / base
    print(json.dumps({"profile": a.profile, "cpus": os.cpu_count(), "placements": out}))


if __name__ == "__main__":
    main()
