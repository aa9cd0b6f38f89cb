"""One simulated radar: scene + trajectory + hardware -> raw frames and their ground truth.

Frame ``k`` covers ``[t_offset + k T_frame, ... + loops T_loop]`` (architecture.md 4.3 timing);
its scatterers are taken from the scene at the pose of the frame's middle chirp and its
geometry is evaluated chirp by chirp (:mod:`onboard_agent.sim.radar.fmcw`). Raw bytes come out
exactly as the DCA1000 would deliver them (:mod:`onboard_agent.sim.radar.adc`), so the project's
decoder and cube assembler see the simulated scene through the hardware path.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.sim.radar.adc import AdcStage
from onboard_agent.sim.radar.fmcw import FmcwSynth, Impairments, Pose, Trajectory, frame_start_s
from onboard_agent.sim.radar.motion import SampledTrajectory
from onboard_agent.sim.radar.scenes import FrontScene, Scene


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame. Times in s; ``velocity`` (3,) m/s in the radar frame (col,
    row, boresight) averaged over the frame's chirps; ``altitude`` m above the floor (mean);
    ``labels`` / ``materials`` / ``distances`` (m) per forward sector (None for the downward
    radar; see :meth:`FrontScene.labels`)."""

    index: int
    t_start: float
    t_end: float
    velocity: np.ndarray
    altitude: float
    labels: np.ndarray | None = None
    materials: tuple[str, ...] | None = None
    distances: np.ndarray | None = None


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
        return self.adc.encode(self.cube(index), self.impairments, self.rng)

    def truth(self, index: int) -> FrameTruth:
        t = self.frame_t0(index) + self.synth.chirp_times_s
        traj = self.trajectory
        if isinstance(traj, SampledTrajectory):
            vel = traj.array_velocity(t).mean(axis=0)
            alt = float(traj.altitude(t).mean())
        else:
            vel = np.einsum("tk,tkj->tj", traj.velocity(t), traj.rotation(t)).mean(axis=0)
            alt = float(-traj.position(t)[:, 2].mean())
        labels = materials = distances = None
        if isinstance(self.scene, FrontScene):
            labels, mats, distances = self.scene.labels(self.mid_pose(index))
            materials = tuple(mats)
        t_end = self.frame_t0(index) + self.radar.active_time_ms * 1e-3
        return FrameTruth(index, self.frame_t0(index), t_end, vel, alt, labels, materials,
                          distances)


TRUTH_NAME = "truth.csv"
"""Ground truth a simulated capture folder carries beside its raw data."""
DOWN_TRUTH_COLUMNS = ("frame", "t", "vx", "vy", "altitude", "flow_x", "flow_y")
FRONT_TRUTH_COLUMNS = ("frame", "t", "present_left", "present_center", "present_right",
                       "material_left", "material_center", "material_right")


def write_truth_csv(sim: RadarSim, frames: int, path: Path) -> None:
    """One row per frame: down -> velocity (m/s, array frame), altitude (m) and flow (rad/s);
    front -> obstacle present per sector (0/1) and the nearest material. ``t`` is the end of
    the frame's last chirp, as in ``batmobility replay``'s CSV (architecture.md 4.4)."""
    front = isinstance(sim.scene, FrontScene)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(FRONT_TRUTH_COLUMNS if front else DOWN_TRUTH_COLUMNS)
        for k in range(frames):
            tr = sim.truth(k)
            if front:
                assert tr.labels is not None and tr.materials is not None
                w.writerow([k, f"{tr.t_end:.6f}", *(int(b) for b in tr.labels), *tr.materials])
            else:
                vx, vy = float(tr.velocity[0]), float(tr.velocity[1])
                h = tr.altitude
                w.writerow([k, f"{tr.t_end:.6f}", f"{vx:.6f}", f"{vy:.6f}", f"{h:.4f}",
                            f"{vx / h:.6f}", f"{vy / h:.6f}"])
