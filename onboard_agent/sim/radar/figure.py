"""The documentation figure: simulated doppler-angle heatmaps (the project's DSP) for a few
motions and surfaces. ``python -m onboard_agent.sim.radar.figure docs/img/sim_heatmaps.png``."""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.fmcw import Impairments
from onboard_agent.sim.radar.scenes import make_down_scene
from onboard_agent.sim.radar.simulator import RadarSim

MOTIONS = {"+X 0.8 m/s": (0.8, 0.0, 0.0), "+Y 0.8 m/s": (0.0, 0.8, 0.0),
           "-X+Y 0.6 m/s": (-0.42, 0.42, 0.0), "hover (still)": (0.0, 0.0, 0.0)}
SURFACES = ("carpet", "concrete", "metal")


def heatmap(surface: str, velocity: tuple[float, float, float], profile: str = "40hz"
            ) -> np.ndarray:
    prof = load_profile(profile)
    rng = np.random.default_rng(5)
    traj = motion.constant(velocity, 1.0, 0.3)
    scene = make_down_scene(surface, rng, 2000)
    sim = RadarSim(prof.down, scene, traj, Impairments(noise_counts=8.0), rng)
    asm, proc = CubeAssembler(prof.down), FlowProcessor(prof)
    out = None
    for k in range(4):
        out = proc.update(asm.frame_bytes(sim.raw(k), k).cube)
    assert out is not None and out.heatmap is not None
    return out.heatmap


def main(path: str) -> None:
    fig, axes = plt.subplots(len(MOTIONS), 2 * len(SURFACES), figsize=(13, 8.5))
    for i, (label, vel) in enumerate(MOTIONS.items()):
        for j, surface in enumerate(SURFACES):
            h = heatmap(surface, vel)
            for c, axis in enumerate("XY"):
                ax = axes[i, 2 * j + c]
                ax.imshow(h[c], origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto",
                          extent=(-60, 60, -1, 1))
                ax.set_xticks([-60, 0, 60])
                ax.set_yticks([])
                if i == 0:
                    ax.set_title(f"{surface} {axis}", fontsize=9)
                if j == 0 and c == 0:
                    ax.set_ylabel(label, fontsize=9)
    fig.suptitle("Simulated doppler-angle heatmaps, 40hz profile, altitude 1 m (rows: "
                 "doppler low -> high; columns: angle -60..60 deg)", fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs/img/sim_heatmaps.png")
