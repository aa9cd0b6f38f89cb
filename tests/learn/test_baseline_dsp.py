"""The physics baseline on heatmaps from the project's own simulator and DSP (the whole
hardware path: FMCW synthesis -> raw LVDS bytes -> cube assembly -> FIFO -> Algorithm 1):
signs and magnitudes of vx, vy must match the radar's true velocity in the array frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.dsp.flow_quality import HeatmapAxes, baseline_velocity
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.fmcw import Impairments
from onboard_agent.sim.radar.scenes import make_down_scene
from onboard_agent.sim.radar.simulator import RadarSim


def _heatmap_and_truth(profile_name: str, v_ned: tuple[float, float], seed: int):
    prof = load_profile(profile_name)
    down = prof.down
    rng = np.random.default_rng(seed)
    frames = math.ceil(prof.fifo_loops / down.loops_per_frame)
    seconds = frames * down.frame_period_ms * 1e-3 + 0.05
    traj = motion.constant((v_ned[0], v_ned[1], 0.0), 1.2, seconds)
    scene = make_down_scene("carpet", rng, 1500, vary=False)
    sim = RadarSim(down, scene, traj, Impairments(), rng)
    asm, proc = CubeAssembler(down), FlowProcessor(prof)
    res = None
    for k in range(frames):
        res = proc.update(asm.frame_bytes(sim.raw(k), k).cube)
    assert res is not None and res.heatmap is not None, res
    truth = traj.array_velocity(np.array([sim.frame_t0(frames - 1)]))[0, :2]
    return res.heatmap, truth, HeatmapAxes.from_profile(prof)


@pytest.mark.parametrize(("profile", "v_ned"), [("40hz", (0.8, 0.0)), ("40hz", (0.0, 0.8)),
                                               ("40hz", (-0.6, 0.6)), ("50hz", (1.2, -0.4))])
def test_baseline_matches_simulated_motion(profile: str, v_ned: tuple[float, float]) -> None:
    heatmap, truth, axes = _heatmap_and_truth(profile, v_ned, seed=4)
    est = baseline_velocity(heatmap, axes).velocity
    big = np.abs(truth) > 0.3
    assert np.all(np.sign(est[big]) == np.sign(truth[big])), (est, truth)
    np.testing.assert_allclose(est, truth, atol=0.25)
