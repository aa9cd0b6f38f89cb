"""Closed-loop hook: the vehicle's true state at a frame time -> that frame of both radars.

The simulated PX4 (:mod:`onboard_agent.sim.vehicle`) integrates the flight; at every radar
frame time the demo passes its :class:`TrueState` here and gets the downward and forward raw
frames the radars would stream (same bytes as hardware). Within a frame the motion is
extrapolated from that state (constant velocity and yaw rate, fixed roll and pitch: a 25 ms
frame is short against the vehicle's dynamics). The world is fixed for the whole run: one
floor surface (re-sampled around the vehicle as it travels) and one forward scene: a random
``layout`` placed relative to the first pose, or the ``front_scene`` given (e.g. the
obstacles of a mission course, built from :mod:`onboard_agent.sim.scenes` parts).

Live use picks scatterer counts adaptively: after every frame the render time is compared
with ``budget_ms`` and the density of the next surface sample is scaled (within
[``min_points``, ``max_points``]), so the loop keeps up on a slow machine and uses full
fidelity on a fast one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from onboard_agent.radar.profile import Profile
from onboard_agent.sim import motion
from onboard_agent.sim.adc import AdcStage, sample_impairments
from onboard_agent.sim.fmcw import FmcwSynth, Impairments, Pose
from onboard_agent.sim.scenes import DownScene, FrontScene, make_down_scene, make_front_scene


class VehicleState(Protocol):
    """What the hook reads of the vehicle's truth (``sim.vehicle.TrueState`` has it): NED
    position m, velocity m/s, attitude rad, yaw rate rad/s, time s."""

    @property
    def t(self) -> float: ...
    @property
    def position(self) -> tuple[float, float, float]: ...
    @property
    def velocity(self) -> tuple[float, float, float]: ...
    @property
    def roll(self) -> float: ...
    @property
    def pitch(self) -> float: ...
    @property
    def yaw(self) -> float: ...
    @property
    def yaw_rate(self) -> float: ...


@dataclass(frozen=True)
class Extrapolated:
    """A :class:`~onboard_agent.sim.fmcw.Trajectory` from one state: constant velocity and
    yaw rate, fixed roll and pitch, radar mounted with ``mount``."""

    state: VehicleState
    mount: np.ndarray

    def position(self, t: np.ndarray) -> np.ndarray:
        dt = np.asarray(t) - self.state.t
        return np.asarray(self.state.position) + dt[:, None] * np.asarray(self.state.velocity)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return np.tile(np.asarray(self.state.velocity, float), (len(t), 1))

    def rotation(self, t: np.ndarray) -> np.ndarray:
        s = self.state
        yaw = s.yaw + s.yaw_rate * (np.asarray(t) - s.t)
        n = len(yaw)
        return motion.ypr_matrix(yaw, np.full(n, s.pitch), np.full(n, s.roll)) @ self.mount


@dataclass
class _Radar:
    synth: FmcwSynth
    adc: AdcStage
    imp: Impairments
    mount: np.ndarray
    last_ms: float = 0.0


class ClosedLoopRadars:
    """Both radars driven by the vehicle's true state (see the module docstring)."""

    def __init__(self, profile: Profile, surface: str = "carpet", layout: str = "open",
                 seed: int = 0, budget_ms: float = 6.0, min_points: int = 150,
                 max_points: int = 2000, front_scene: FrontScene | None = None) -> None:
        self.profile = profile
        self.rng = np.random.default_rng(seed)
        self.budget_ms = budget_ms
        self.min_points, self.max_points = min_points, max_points
        self.surface, self.layout = surface, layout
        self.down = _Radar(FmcwSynth(profile.down), AdcStage(profile.down),
                           sample_impairments(self.rng, profile.down), motion.MOUNT_DOWN)
        self.front = _Radar(FmcwSynth(profile.front), AdcStage(profile.front),
                            sample_impairments(self.rng, profile.front), motion.MOUNT_FRONT)
        self.down_scene: DownScene | None = None
        self.front_scene: FrontScene | None = front_scene
        self.points = max(min_points, min(max_points, 400))

    def _render(self, radar: _Radar, scene: DownScene | FrontScene, state: VehicleState
                ) -> bytes:
        t0 = time.perf_counter()
        traj = Extrapolated(state, radar.mount)
        t_mid = state.t + float(radar.synth.chirp_times_s[len(radar.synth.chirp_times_s) // 2])
        groups = scene.scatterers(Pose.of(traj, t_mid))
        cube = radar.synth.frame(traj, state.t, groups, radar.imp)
        raw = radar.adc.encode(cube, radar.imp.noise_counts, self.rng)
        radar.last_ms = (time.perf_counter() - t0) * 1e3
        return raw

    def _adapt(self) -> None:
        """Scale the surface density so that both radars together meet the budget."""
        spent = self.down.last_ms + self.front.last_ms
        if spent <= 0:
            return
        factor = min(1.5, max(0.6, math.sqrt(self.budget_ms / spent)))
        new = int(min(self.max_points, max(self.min_points, self.points * factor)))
        if abs(new - self.points) > 0.25 * self.points and self.down_scene is not None:
            self.points = new
            self.down_scene.n_ground = new
            self.down_scene.resample()

    def step(self, state: VehicleState) -> tuple[bytes, bytes]:
        """Raw bytes of the downward and forward frames that start at ``state.t``."""
        if self.down_scene is None:
            p = state.position
            self.down_scene = make_down_scene(self.surface, self.rng, self.points,
                                              center=(p[0], p[1]))
        if self.front_scene is None:
            start = Pose.of(Extrapolated(state, motion.MOUNT_FRONT), state.t)
            self.front_scene = make_front_scene(self.rng, start, self.layout, n_scale=0.3)
        down = self._render(self.down, self.down_scene, state)
        front = self._render(self.front, self.front_scene, state)
        self._adapt()
        return down, front

    @property
    def render_ms(self) -> tuple[float, float]:
        """Time the last frame of each radar took to synthesise (ms)."""
        return self.down.last_ms, self.front.last_ms
