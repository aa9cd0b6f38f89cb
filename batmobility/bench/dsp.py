"""DSP benchmark, run pinned to one core by ``batmobility bench dsp``.

``python -m batmobility.bench.dsp --profile 40hz ...`` pins itself to ``--core``
(the parent sets single-threaded BLAS through the environment before numpy loads), with
``--realtime`` also to SCHED_FIFO (so that other processes on a shared machine cannot
preempt it; the kernel still keeps 5 % of the core for them), then
times, per profile, the fast downward update (per stage and total) and the plain reference
downward update on the same cubes, interleaved so that both see the same machine
conditions, and the same pair for the forward Capon update. It prints one JSON object on
stdout: times in microseconds, p50 and p99.

Cubes: seeded complex Gaussian noise at ADC-code scale (sigma 20 counts per I/Q) plus a
strong static near-range return (TX-RX leakage) and a moving point reflector. The kernels
have no data-dependent branches, so timing does not depend on the scene.

The Doppler ego-motion estimator (:mod:`onboard_agent.dsp.ego_motion`) does depend on the
scene (its cost grows with the floor cells it fits, up to ``max_cells``), so it is timed on
simulated frames over carpet at 1 m, 0.4 m/s diagonally (every frame fills ``max_cells``),
interleaved with the fast downward DSP update on the same frames; its ratio is ego-motion
time over DSP time.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from onboard_agent.dsp.capon import CAPON_STAGES, CaponProcessor
from onboard_agent.dsp.ego_motion import EGO_STAGES, EgoMotionEstimator
from onboard_agent.dsp.flow import FLOW_STAGES, FlowProcessor
from onboard_agent.dsp.reference import ReferenceFlow, reference_range_angle
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.profile import Profile, load_profile

POOL = 8  # distinct frames cycled through
REALTIME_PRIORITY = 10


def bench_cubes(radar: RadarConfig, seed: int) -> list[np.ndarray]:
    """``POOL`` frames (loops, channels, samples) complex64 of noise, leakage and a mover."""
    rng = np.random.default_rng(seed)
    loops, ch, ns = radar.loops_per_frame, radar.num_virtual, radar.samples
    n = np.arange(ns)
    leak = 3000.0 * np.exp(2j * np.pi * 0.5 * n / ns)  # half a range bin from zero
    out = []
    for f in range(POOL):
        noise = rng.standard_normal((loops, ch, ns)) + 1j * rng.standard_normal((loops, ch, ns))
        slow = np.exp(2j * np.pi * 0.07 * (np.arange(loops) + f * loops))[:, None, None]
        mover = 200.0 * slow * np.exp(-1j * np.pi * 0.4 * np.arange(ch))[None, :, None]
        cube = 20.0 * noise + leak + mover * np.exp(2j * np.pi * 9 * n / ns)
        out.append(cube.astype(np.complex64))
    return out


def _stats(us: np.ndarray) -> list[float]:
    return [float(np.percentile(us, 50)), float(np.percentile(us, 99))]


def _time_pair(
    fast: Callable[[np.ndarray], Any],
    ref: Callable[[np.ndarray], Any],
    cubes: list[np.ndarray],
    runs: int,
    ref_runs: int,
    stage_ns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interleaved timing (us): after every ``runs // ref_runs`` fast updates one reference
    update, so that both see the same machine conditions, then one untimed fast update (the
    reference's allocations flush the caches, which the flight path never suffers).
    Returns (fast total, fast stages, reference total)."""
    total = np.empty(runs)
    stages = np.empty((runs, stage_ns.size))
    ref_total = np.empty(ref_runs)
    every = max(1, runs // ref_runs)
    clock = time.perf_counter_ns
    r = 0
    for i in range(runs):
        cube = cubes[i % len(cubes)]
        t0 = clock()
        fast(cube)
        total[i] = (clock() - t0) / 1e3
        stages[i] = stage_ns / 1e3
        if i % every == every - 1 and r < ref_runs:
            t0 = clock()
            ref(cube)
            ref_total[r] = (clock() - t0) / 1e3
            r += 1
            fast(cube)
    return total, stages, ref_total[:r]


def _summary(total: np.ndarray, stages: np.ndarray, ref_total: np.ndarray,
             names: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "stages": {n: _stats(stages[:, i]) for i, n in enumerate(names)},
        "total": _stats(total),
        "reference": _stats(ref_total),
    }
    out["ratio_p50"] = out["reference"][0] / out["total"][0]
    out["ratio_p99"] = out["reference"][1] / out["total"][1]
    return out


EGO_HEIGHT_M = 1.0
EGO_VELOCITY_M_S = (0.28, 0.28)


def floor_cubes(profile: Profile, seed: int) -> list[np.ndarray]:
    """``POOL`` simulated downward frames over carpet (byte-exact path, module docstring)."""
    from onboard_agent.radar.cube import CubeAssembler  # the simulator only for this bench
    from onboard_agent.sim.px4.vehicle import TrueState
    from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars

    world = ClosedLoopRadars(profile, "carpet", "open", seed=seed)
    asm = CubeAssembler(profile.down)
    period = profile.down.frame_period_ms / 1000
    (vx, vy), h = EGO_VELOCITY_M_S, EGO_HEIGHT_M
    out = []
    for k in range(POOL):
        t = k * period
        state = TrueState(t, (vx * t, vy * t, -h), (vx, vy, 0.0), 0.0, 0.0, 0.0, 0.0, True)
        down, _ = world.step(state)
        out.append(asm.frame_bytes(down, k).cube)
    return out


def bench_ego_motion(profile: Profile, updates: int, seed: int) -> dict[str, Any]:
    """Ego-motion per frame vs the fast downward DSP update, interleaved, microseconds."""
    cubes = floor_cubes(profile, seed)
    flow, ego = FlowProcessor(profile), EgoMotionEstimator(profile.down)
    for i in range(2 * POOL):
        flow.update(cubes[i % POOL])
        ego.estimate(cubes[i % POOL], EGO_HEIGHT_M)
    gc.collect()
    clock = time.perf_counter_ns
    total, dsp = np.empty(updates), np.empty(updates)
    stages = np.empty((updates, len(EGO_STAGES)))
    valid = cells = 0
    for i in range(updates):
        cube = cubes[i % POOL]
        t0 = clock()
        flow.update(cube)
        t1 = clock()
        r = ego.estimate(cube, EGO_HEIGHT_M)
        t2 = clock()
        dsp[i], total[i] = (t1 - t0) / 1e3, (t2 - t1) / 1e3
        stages[i] = ego.stage_ns / 1e3
        valid += r.valid
        cells += r.cells
    out: dict[str, Any] = {
        "stages": {n: _stats(stages[:, i]) for i, n in enumerate(EGO_STAGES)},
        "total": _stats(total),
        "dsp": _stats(dsp),
        "valid_fraction": valid / updates,
        "mean_cells": cells / updates,
    }
    out["ratio_p50"] = out["total"][0] / out["dsp"][0]
    out["ratio_p99"] = out["total"][1] / out["dsp"][1]
    return out


def bench_profile(profile: Profile, updates: int, ref_updates: int, seed: int) -> dict[str, Any]:
    """Timings of one profile: {"down": {...}, "front": {...}}, microseconds."""
    result: dict[str, Any] = {}
    down = bench_cubes(profile.down, seed)
    fast, ref = FlowProcessor(profile), ReferenceFlow(profile)
    for i in range(POOL + 2):  # fill both FIFOs, warm caches
        fast.update(down[i % POOL])
        ref.update(down[i % POOL])
    if not fast.update(down[0]).valid:
        raise RuntimeError(f"{profile.name}: fast downward update not valid on bench cubes")
    gc.collect()
    timed = _time_pair(fast.update, ref.update, down, updates, ref_updates, fast.stage_ns)
    result["down"] = _summary(*timed, FLOW_STAGES)
    front = bench_cubes(profile.front, seed + 1)
    capon = CaponProcessor(profile)
    for i in range(POOL):
        capon.update(front[i])
        reference_range_angle(front[i], profile)
    gc.collect()
    timed = _time_pair(capon.update, lambda c: reference_range_angle(c, profile), front,
                       updates, ref_updates, capon.stage_ns)
    result["front"] = _summary(*timed, CAPON_STAGES)
    result["ego_motion"] = bench_ego_motion(profile, updates, seed)
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--profile", action="append", required=True)
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--ref-updates", type=int, default=200)
    parser.add_argument("--core", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--realtime", action="store_true")
    args = parser.parse_args(argv)
    os.sched_setaffinity(0, {args.core})
    scheduler = "SCHED_OTHER"
    if args.realtime:  # not preempted by ordinary processes sharing the core
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
            scheduler = f"SCHED_FIFO {REALTIME_PRIORITY}"
        except PermissionError:
            scheduler = "SCHED_OTHER (SCHED_FIFO not permitted)"
    out: dict[str, Any] = {
        "core": args.core,
        "scheduler": scheduler,
        "cpu": _cpu_name(),
        "numpy": np.__version__,
        "profiles": {},
    }
    for name in args.profile:
        out["profiles"][name] = bench_profile(
            load_profile(name), args.updates, args.ref_updates, args.seed
        )
    json.dump(out, sys.stdout)


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


if __name__ == "__main__":
    main()
