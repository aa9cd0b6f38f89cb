"""One simulated radar: scene + trajectory + hardware -> raw frames and their ground truth.

Frame ``k`` covers ``[t_offset + k T_frame, ... + loops T_loop]`` (ARCHITECTURE 4.3 timing);
its scatterers are taken from the scene at the pose of the frame's middle chirp and its
geometry is evaluated chirp by chirp (:mod:`onboard_agent.sim.fmcw`). Raw bytes come out
exactly as the DCA1000 would deliver them (:mod:`onboard_agent.sim.adc`), so the project's
decoder and cube assembler see the simulated scene through the hardware path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.sim.adc import AdcStage
from onboard_agent.sim.fmcw import FmcwSynth, Impairments, Pose, Trajectory, frame_start_s
from onboard_agent.sim.motion import SampledTrajectory
from onboard_agent.sim.scenes import FrontScene, Scene


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame. Times in s; ``velocity`` (3,) m/s in the radar frame (col,
    row, boresight) averaged over the frame's chirps; ``altitude`` m above the floor (mean);
    ``labels`` / ``materials`` per forward sector (None for the downward radar)."""

    index: int
    t_start: float
    t_end: float
    velocity: np.ndarray
    altitude: float
    labels: np.ndarray | None = None
    materials: tuple[str, ...] | None = None


class RadarSim:
    """Frames of one radar flying ``trajectory`` through ``scene`` (deterministic given rng)."""

    def __init__(self, radar: RadarConfig, scene: Scene, trajectory: Trajectory,
                 impairments: Impairments, rng: np.random.Generator, t_offset: float = 0.0
                 ) -> None:
        self.radar = radar
        self.scene = scene
        self.trajectory = trajectory
        self.impairments = impairments
        self.rng = rng
        self.t_offset = t_offset
        self.synth = FmcwSynth(radar)
        self.adc = AdcStage(radar)

    def frame_t0(self, index: int) -> float:
        return self.t_offset + frame_start_s(self.radar, index)

    def mid_pose(self, index: int) -> Pose:
        t = self.frame_t0(index) + float(self.synth.chirp_times_s[len(self.synth.chirp_times_s)
                                                                  // 2])
        return Pose.of(self.trajectory, t)

    def cube(self, index: int) -> np.ndarray:
        """Noise-free physical cube (loops, V, samples) of frame ``index``."""
        groups = self.scene.scatterers(self.mid_pose(index))
        return self.synth.frame(self.trajectory, self.frame_t0(index), groups,
                                self.impairments)

    def raw(self, index: int) -> bytes:
        """Raw LVDS bytes of frame ``index`` (noise and quantisation included)."""
        return self.adc.encode(self.cube(index), self.impairments.noise_counts, self.rng)

    def truth(self, index: int) -> FrameTruth:
        t = self.frame_t0(index) + self.synth.chirp_times_s
        traj = self.trajectory
        if isinstance(traj, SampledTrajectory):
            vel = traj.array_velocity(t).mean(axis=0)
            alt = float(traj.altitude(t).mean())
        else:
            vel = np.einsum("tk,tkj->tj", traj.velocity(t), traj.rotation(t)).mean(axis=0)
            alt = float(-traj.position(t)[:, 2].mean())
        labels = materials = None
        if isinstance(self.scene, FrontScene):
            lab, mats = self.scene.labels(self.mid_pose(index))
            labels, materials = lab, tuple(mats)
        t_end = self.frame_t0(index) + self.radar.active_time_ms * 1e-3
        return FrameTruth(index, self.frame_t0(index), t_end, vel, alt, labels, materials)
