"""``batmobility bench``: the benchmark group, and ``bench dsp``.

Every benchmark prints median (p50) and p99 and the ratio to a plain reference measured in
the same run. :func:`bench_group` returns the group (creating it once) for other modules to
add their commands; :func:`run_pinned` runs a benchmark module in a child process pinned to
one core with single-threaded BLAS / OpenMP (set before numpy loads).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import Annotated, Any

import typer

from onboard_agent.errors import UserError
from onboard_agent.radar.profile import available_profiles, load_profile

SINGLE_THREAD_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
# downward update p99 and forward update p99 targets (us), fast/reference minimum ratio
DOWN_P99_TARGET_US = 500.0
FRONT_P99_TARGET_US = 1000.0
MIN_RATIO = 5.0


def bench_group(app: typer.Typer) -> typer.Typer:
    """The ``bench`` sub-app of ``app`` (created on first use)."""
    for g in app.registered_groups:
        if g.name == "bench" and g.typer_instance is not None:
            return g.typer_instance
    group = typer.Typer(
        help="Benchmarks: median and p99 with the ratio to a plain reference in the same run.",
        no_args_is_help=True,
    )
    app.add_typer(group, name="bench")
    return group


def default_core() -> int:
    """The highest-numbered core this process may run on."""
    return max(os.sched_getaffinity(0))


def run_pinned(module: str, args: list[str], core: int) -> str:
    """Run ``python -m module args --core core`` single-threaded; return its stdout."""
    if core not in os.sched_getaffinity(0):
        raise UserError(
            f"--core {core}: not available; allowed {sorted(os.sched_getaffinity(0))}"
        )
    env = {**os.environ, **SINGLE_THREAD_ENV}
    cmd = [sys.executable, "-m", module, *args, "--core", str(core)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise UserError(f"benchmark {module} failed:\n{proc.stderr.strip()}")
    return proc.stdout


def _row(label: str, stats: list[float]) -> str:
    return f"  {label:<22}{stats[0]:>10.1f}{stats[1]:>10.1f}"


def format_dsp(result: dict[str, Any]) -> str:
    """Human-readable table of a ``batmobility.bench.dsp`` result."""
    lines = [
        f"DSP benchmark, one core (#{result['core']}: {result['cpu']}), "
        f"{result['scheduler']}, numpy {result['numpy']}, single-threaded BLAS; "
        "times in microseconds",
    ]
    verdict = []
    for name, prof in result["profiles"].items():
        lines.append(f"\nprofile {name}{'':<14}{'p50 us':>10}{'p99 us':>10}")
        for path, title in (("down", "downward update"), ("front", "forward update")):
            r = prof[path]
            lines.append(f" {title}")
            lines += [_row(stage, s) for stage, s in r["stages"].items()]
            lines.append(_row("total (fast)", r["total"]))
            lines.append(_row("total (reference)", r["reference"]))
            lines.append(f"  {'speed-up vs reference':<22}{r['ratio_p50']:>9.1f}x"
                         f"{r['ratio_p99']:>9.1f}x")
            target = DOWN_P99_TARGET_US if path == "down" else FRONT_P99_TARGET_US
            ok = r["total"][1] <= target and r["ratio_p50"] >= MIN_RATIO
            verdict.append(f"{name} {path}: p99 {r['total'][1]:.0f} us (target <= "
                           f"{target:.0f}), {r['ratio_p50']:.1f}x (target >= {MIN_RATIO:g}x)"
                           f" {'ok' if ok else 'MISSED'}")
        ego = prof.get("ego_motion")
        if ego is not None:
            lines.append(" Doppler ego-motion, one frame (simulated carpet, 1 m, 0.4 m/s)")
            lines += [_row(stage, s) for stage, s in ego["stages"].items()]
            lines.append(_row("total (ego-motion)", ego["total"]))
            lines.append(_row("downward DSP update", ego["dsp"]))
            lines.append(f"  {'ego-motion / DSP':<22}{ego['ratio_p50']:>9.2f}x"
                         f"{ego['ratio_p99']:>9.2f}x")
            lines.append(f"  valid {ego['valid_fraction']:.0%}, {ego['mean_cells']:.0f} cells "
                         "per frame")
            ok = ego["total"][1] <= DOWN_P99_TARGET_US
            verdict.append(f"{name} ego-motion: p99 {ego['total'][1]:.0f} us (target <= "
                           f"{DOWN_P99_TARGET_US:.0f}) {'ok' if ok else 'MISSED'}")
    return "\n".join([*lines, "", *verdict])


def dsp_command(
    profile: Annotated[list[str] | None, typer.Option(
        "--profile", "-p", help="profile name, repeatable (default: all shipped profiles)")] = None,
    updates: Annotated[int, typer.Option(min=50, help="timed fast updates per path")] = 2000,
    ref_updates: Annotated[int, typer.Option(min=10, help="timed reference updates")] = 200,
    core: Annotated[int | None, typer.Option(help="CPU core to pin to (default: last)")] = None,
    realtime: Annotated[bool, typer.Option(
        help="run under SCHED_FIFO so other processes on the core cannot preempt it")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print the raw JSON")] = False,
) -> None:
    """Per-stage p50 / p99 of the downward and forward DSP updates per profile, on one
    core, with the speed-up over the plain reference on the same cubes."""
    names = list(profile or available_profiles())
    for n in names:
        load_profile(n)  # unknown names fail here, with the list of known ones
    args = ["--updates", str(updates), "--ref-updates", str(ref_updates)]
    for n in names:
        args += ["--profile", n]
    if realtime:
        args.append("--realtime")
    out = run_pinned("batmobility.bench.dsp", args, default_core() if core is None
                     else core)
    result = json.loads(out)
    print(json.dumps(result, indent=1) if as_json else format_dsp(result))


def register(app: typer.Typer) -> None:
    bench_group(app).command("dsp")(dsp_command)
