"""Simulator benchmark (run by ``batmobility bench sim`` pinned to one core, single-threaded
BLAS): frames per second per board at dataset fidelity and in the adaptive closed loop, the
ratio to the direct sample-by-sample reference, and dataset samples per second. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.datasets.dataset import collision_job, flow_job
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.adc import AdcStage
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars
from onboard_agent.sim.radar.fmcw import FmcwSynth, Impairments, Pose, Scatterers, direct_frame
from onboard_agent.sim.radar.scenes import make_down_scene, make_front_scene


def _times_ms(fn: Callable[[], object], n: int) -> list[float]:
    fn()
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return out


def _stats(t: list[float]) -> dict[str, float]:
    return {"p50_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
            "frames_per_s": 1e3 / float(np.median(t))}


@dataclass
class _State:
    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0


def run(profile_name: str, frames: int, ref_frames: int, jobs: int) -> dict[str, Any]:
    prof = load_profile(profile_name)
    rng = np.random.default_rng(0)
    result: dict[str, Any] = {"profile": profile_name, "cpu": platform.processor() or
                              platform.machine(), "numpy": np.__version__}
    for role in ("down", "front"):
        radar = prof.radar(role)
        mount = motion.MOUNT_DOWN if role == "down" else motion.MOUNT_FRONT
        traj = motion.constant((0.8, 0.3, 0.0), 1.2, 1.0, mount=mount)
        pose = Pose.of(traj, 0.01)
        scene = (make_down_scene("carpet", rng, 2000) if role == "down"
                 else make_front_scene(rng, pose, "corridor"))
        groups = scene.scatterers(pose)
        synth, adc, imp = FmcwSynth(radar), AdcStage(radar), Impairments()

        def fast_frame(synth: FmcwSynth = synth, adc: AdcStage = adc,
                       traj: motion.SampledTrajectory = traj,
                       groups: list[Scatterers] = groups, imp: Impairments = imp) -> bytes:
            return adc.encode(synth.frame(traj, 0.0, groups, imp), imp, rng)

        def ref_frame(synth: FmcwSynth = synth, traj: motion.SampledTrajectory = traj,
                      groups: list[Scatterers] = groups, imp: Impairments = imp
                      ) -> np.ndarray:
            return direct_frame(synth, traj, 0.0, groups, imp)

        fast = _times_ms(fast_frame, frames)
        ref = _times_ms(ref_frame, ref_frames)
        result[role] = {"scatterers": int(sum(len(g) for g in groups)), "fast": _stats(fast),
                        "reference": _stats(ref),
                        "ratio_p50": float(np.median(ref) / np.median(fast))}
    loop = ClosedLoopRadars(prof, budget_ms=6.0)
    period = prof.frame_period_ms * 1e-3
    k = [0]

    def step() -> None:
        t = k[0] * period
        loop.step(_State(t, (0.5 * t, 0.0, -1.0), (0.5, 0.0, 0.0)))
        k[0] += 1

    for _ in range(40):  # let the adaptation settle
        step()
    result["closed_loop"] = {**_stats(_times_ms(step, frames)), "points": loop.points,
                             "period_ms": prof.frame_period_ms}
    for name, fn, key in (("flow", flow_job, "heatmaps"), ("collision", collision_job,
                                                            "crops")):
        t0 = time.perf_counter()
        n = sum(len(fn(profile_name, 0, "train", j)[key]) for j in range(jobs))
        dt = time.perf_counter() - t0
        result[f"dataset_{name}"] = {"samples": n, "seconds": dt, "samples_per_s": n / dt}
    return result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="40hz")
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--ref-frames", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=3)
    ap.add_argument("--core", type=int, default=None)
    a = ap.parse_args()
    if a.core is not None:
        os.sched_setaffinity(0, {a.core})
    res = run(a.profile, a.frames, a.ref_frames, a.jobs)
    res["core"] = a.core
    print(json.dumps(res))


if __name__ == "__main__":
    main()
