"""How strongly each obstacle returns in its own sector, and how that bounds detection.

For every obstacle crop (label 1) of collision jobs built as the dataset builds them
(:func:`~onboard_agent.sim.datasets.dataset.collision_sim`: the same scenes, walks and radar units;
the random draws after the first frame differ, since rendering an obstacle alone resamples
its facets from the scene's generator), the labelled obstacle -- the nearest one
in the sector, :meth:`FrontScene.nearest` -- is rendered alone (its scatterers and their
floor-bounce images, no floor, no other obstacle, no leakage) with the frame's thermal noise,
through the same Capon processor. Its **SNR** (dB) is the strongest cell of the sector within
``SNR_RANGE_M`` over the median cell of the same noise alone. On noise alone that ratio is
about 2 dB (99.9th percentile 3.2 dB on the 40hz chirp), so an SNR of 6 dB is a return well
above the noise: what hides it in the real crop is the rest of the scene (floor, other
obstacles, leakage), not the receiver.

The collision model's detection rate per SNR band and material then says how much of a
material's misses are weak returns. ``batmobility evaluate visibility`` runs it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from onboard_agent.dsp.capon import CaponProcessor, collision_input_shape
from onboard_agent.jobs import JobRunner, PoolRunner, collect
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.datasets.dataset import SPLIT_IDS, collision_frames, collision_sim
from onboard_agent.sim.radar.obstacles import Obstacle
from onboard_agent.sim.radar.scenes import FrontScene
from onboard_agent.sim.radar.simulator import RadarSim

SNR_RANGE_M = 1.1
"""Rows of the sector searched for the obstacle's strongest cell: the 1 m label range plus
a range bin and a half."""
SNR_BANDS_DB: tuple[float, ...] = (-math.inf, 6.0, 10.0, 15.0, 20.0, 30.0, math.inf)
VISIBILITY_SPLIT = "test"


def obstacle_snr_db(sim: RadarSim, proc: CaponProcessor, index: int, obstacle: Obstacle,
                    sector: int, rng: np.random.Generator) -> float:
    """SNR (dB) of ``obstacle`` alone in ``sector`` of frame ``index`` of ``sim`` (module
    docstring); the thermal noise (``sim.impairments.noise_counts`` per ADC component) is
    drawn from ``rng``."""
    scene = sim.scene
    assert isinstance(scene, FrontScene)
    radar = sim.radar
    shape = (radar.loops_per_frame, radar.num_virtual, radar.samples)
    noise = ((rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
             * sim.impairments.noise_counts).astype(np.complex64)
    groups = [g for g in obstacle.scatterers(sim.mid_pose(index)) if len(g)]
    if scene.bounce_gain > 0:
        groups += [scene.bounce(g) for g in groups]
    cube = sim.synth.frame(sim.trajectory, sim.frame_t0(index), groups, sim.impairments)
    rows = proc.ranges_m <= SNR_RANGE_M
    cols = proc.sectors[sector]
    noise_map = proc.update(noise).power
    assert noise_map is not None  # Gaussian noise always gives a finite Capon map
    floor = float(np.median(noise_map[rows][:, cols]))
    power = proc.update((cube + noise).astype(np.complex64)).power
    if power is None:
        return math.nan
    return (float(power[rows][:, cols].max()) - floor) * 10.0 / math.log(10.0)


def visibility_job(profile_name: str, seed: int, job: int) -> dict[str, np.ndarray]:
    """Obstacle crops of one collision job of ``seed``'s test split: ``crops`` (N, 1, R, W)
    float32 as the model sees them, ``material``, ``distance`` (m) and ``snr_db``."""
    prof = load_profile(profile_name)
    sim = collision_sim(prof, seed, VISIBILITY_SPLIT, job)
    scene = sim.scene
    assert isinstance(scene, FrontScene)
    proc = CaponProcessor(prof)
    noise_rng = np.random.default_rng([seed, SPLIT_IDS[VISIBILITY_SPLIT] + 20, job])
    crops: list[np.ndarray] = []
    mats: list[str] = []
    dists: list[float] = []
    snrs: list[float] = []
    for k, batch in collision_frames(prof, sim):
        nearest, dist = scene.nearest(sim.mid_pose(k))
        for s in np.flatnonzero(dist <= scene.obstacle_range_m):
            ob = nearest[s]
            assert ob is not None
            crops.append(batch[s][None])
            mats.append(ob.material)
            dists.append(float(dist[s]))
            snrs.append(obstacle_snr_db(sim, proc, k, ob, int(s), noise_rng))
    return {
        "crops": np.asarray(crops, np.float32).reshape(len(crops), *collision_input_shape(prof)),
        "material": np.asarray(mats, dtype=str),
        "distance": np.asarray(dists, np.float32),
        "snr_db": np.asarray(snrs, np.float64),
    }


def _crops(arrays: dict[str, np.ndarray]) -> int:
    return int(arrays["crops"].shape[0])


def measure_visibility(profile_name: str, seed: int, jobs: int, workers: int = 2,
                       runner: JobRunner | None = None,
                       progress: Callable[[str], None] | None = print) -> dict[str, np.ndarray]:
    """:func:`visibility_job` for jobs 0 .. ``jobs - 1``, joined in job order, on ``runner``
    (default: a local pool of ``workers``; single-threaded workers either way, so the numbers
    depend neither on the workers nor on their placement)."""
    args = [(profile_name, seed, j) for j in range(jobs)]
    parts = collect(runner or PoolRunner(workers), "visibility", visibility_job, args, _crops,
                    progress=progress)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@dataclass(frozen=True)
class VisibilityTable:
    """Detection rate of obstacle crops per material and SNR band (``detected`` = model
    probability >= 0.5, the decision rule of ``learn.evaluate.evaluate_collision``)."""

    material: np.ndarray
    snr_db: np.ndarray
    detected: np.ndarray

    def markdown(self) -> list[str]:
        """Rows: material, crops, detected share, median SNR, then per band ``n: rate``."""
        bands = list(itertools.pairwise(SNR_BANDS_DB))
        names = [f"< {hi:g} dB" if not math.isfinite(lo) else
                 f">= {lo:g} dB" if not math.isfinite(hi) else f"{lo:g}-{hi:g} dB"
                 for lo, hi in bands]
        lines = ["| material | obstacle crops | detected | median SNR dB | "
                 + " | ".join(names) + " |", "|---" * (4 + len(bands)) + "|"]
        for mat in ["all", *sorted(set(self.material.tolist()))]:
            sel = np.ones(self.material.shape, bool) if mat == "all" else self.material == mat
            cells = []
            for lo, hi in bands:
                b = sel & (self.snr_db >= lo) & (self.snr_db < hi)
                cells.append(f"{b.sum()}: {self.detected[b].mean():.2f}" if b.any() else "0")
            lines.append(f"| {mat} | {sel.sum()} | {self.detected[sel].mean():.3f} | "
                         f"{np.median(self.snr_db[sel]):.1f} | " + " | ".join(cells) + " |")
        return lines
