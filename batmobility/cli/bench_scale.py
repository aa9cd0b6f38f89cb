"""``batmobility bench scale``: dataset samples/s on Ray vs workers and placement, and Ray's
overhead per task (:mod:`batmobility.bench.scale`, run in a child process)."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Annotated

import typer

from batmobility.cli.bench import bench_group
from batmobility.scale import NO_RAY, ray_available
from onboard_agent.errors import UserError
from onboard_agent.radar.profile import load_profile

MIN_SPEEDUP_2 = 1.8
"""The bar: 2 local workers make at least this many times the samples/s of 1."""
MAX_OVERHEAD_PCT = 2.0
"""The bar: Ray's overhead per task under this share of a job's time."""


def scale_command(
    profile: Annotated[str, typer.Option(help="profile of the flow jobs")] = "40hz",
    jobs: Annotated[int, typer.Option(min=2, max=10_000, help="timed jobs per placement "
                                      "(8 samples each)")] = 8,
    nodes: Annotated[int, typer.Option(min=2, max=16, help="nodes of the simulated cluster")]
    = 2,
    as_json: Annotated[bool, typer.Option("--json", help="print the raw JSON")] = False,
) -> None:
    """Flow-dataset samples/s with 1 and 2 local Ray workers and on a simulated cluster of
    1-CPU nodes in this machine; overhead per task; load average before / after each."""
    if not ray_available():
        raise UserError(NO_RAY.format(flag="bench scale"))
    load_profile(profile)
    cmd = [sys.executable, "-m", "batmobility.bench.scale", "--profile", profile, "--jobs",
           str(jobs), "--nodes", str(nodes)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise UserError(f"bench scale failed:\n{proc.stderr.strip()[-4000:]}")
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    if as_json:
        print(json.dumps(r, indent=1))
        return
    print(f"dataset throughput on Ray, flow jobs of {r['profile']} ({jobs} timed jobs per "
          f"placement), {r['cpus']} CPUs")
    print(f"{'placement':<28}{'samples/s':>10}{'x 1 worker':>11}{'job s':>8}"
          f"{'in Ray/task':>17}{'idle/task':>17}{'load before/after':>19}")
    for p in r["placements"]:
        print(f"{p['placement']:<28}{p['samples_per_s']:>10.2f}{p['speedup_vs_1']:>10.2f}x"
              f"{p['job_s_mean']:>8.2f}{p['in_ray_per_task_s'] * 1e3:>8.0f} ms "
              f"{p['in_ray_pct']:>5.1f}%{p['overhead_per_task_s'] * 1e3:>8.0f} ms "
              f"{p['overhead_pct']:>5.1f}%{p['load_before'][0]:>11.2f} / "
              f"{p['load_after'][0]:.2f}")
    two = r["placements"][1]
    worst = max(p["in_ray_pct"] for p in r["placements"][:2])
    print(f"bar: 2 workers {two['speedup_vs_1']:.2f}x (>= {MIN_SPEEDUP_2}) "
          f"{'ok' if two['speedup_vs_1'] >= MIN_SPEEDUP_2 else 'MISSED'}; local in-Ray overhead "
          f"<= {worst:.1f}% (< {MAX_OVERHEAD_PCT}) "
          f"{'ok' if worst < MAX_OVERHEAD_PCT else 'MISSED'}; a load average above the "
          "CPUs makes both meaningless")


def register(app: typer.Typer) -> None:
    """Add ``scale`` to the ``bench`` group."""
    bench_group(app).command("scale")(scale_command)
