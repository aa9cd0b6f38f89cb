"""Closed-loop hook: the vehicle's true state at a frame time -> that frame of both radars.

The simulated PX4 (:mod:`onboard_agent.sim.px4.vehicle`) integrates the flight; at every radar
frame time the demo passes its :class:`TrueState` here and gets the downward and forward raw
frames the radars would stream (same bytes as hardware). Within a frame the motion is
extrapolated from that state (constant velocity and yaw rate, fixed roll and pitch), or,
where the state at the frame's end is known (lockstep flights render a frame when its chirps
are over), interpolated between the two: at 15 Hz a frame lasts 66 ms, and a hovering
vehicle's velocity changes by several mm/s over it. The world is fixed for the whole run: one
floor surface (re-sampled around the vehicle as it travels) and one forward scene: a random
``layout`` placed relative to the first pose, or the ``front_scene`` given (e.g. the
obstacles of a mission course, built from :mod:`onboard_agent.sim.radar.scenes` parts); likewise
a ``down_scene`` given replaces the random floor (e.g. a tilted one), and ``severity`` scales
both radar units' channel residuals (:func:`onboard_agent.sim.radar.adc.sample_impairments`).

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

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.profile import Profile
from onboard_agent.sim.radar import motion
from onboard_agent.sim.radar.adc import AdcStage, sample_impairments
from onboard_agent.sim.radar.fmcw import FmcwSynth, Impairments, Pose
from onboard_agent.sim.radar.scenes import DownScene, FrontScene, make_down_scene, make_front_scene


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
    """A :class:`~onboard_agent.sim.radar.fmcw.Trajectory` from one state: constant velocity and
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


@dataclass(frozen=True)
class Interpolated:
    """A :class:`~onboard_agent.sim.radar.fmcw.Trajectory` between two states of the vehicle:
    position and velocity by the cubic (Hermite) through both ends' positions and velocities,
    attitude linear between them; radar mounted with ``mount``. The motion a frame's chirps
    saw, once the state at its end is known."""

    start: VehicleState
    end: VehicleState
    mount: np.ndarray

    def _s(self, t: np.ndarray) -> tuple[np.ndarray, float]:
        span = max(self.end.t - self.start.t, 1e-9)
        return (np.asarray(t, dtype=float) - self.start.t) / span, span

    def _ends(self, span: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Both ends' positions (m) and velocities scaled to the unit interval (m)."""
        a, b = self.start, self.end
        return (np.asarray(a.position), np.asarray(b.position),
                np.asarray(a.velocity) * span, np.asarray(b.velocity) * span)

    def position(self, t: np.ndarray) -> np.ndarray:
        s, span = self._s(t)
        p0, p1, v0, v1 = self._ends(span)
        s2, s3 = s * s, s * s * s
        return ((2 * s3 - 3 * s2 + 1)[:, None] * p0 + (s3 - 2 * s2 + s)[:, None] * v0
                + (-2 * s3 + 3 * s2)[:, None] * p1 + (s3 - s2)[:, None] * v1)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        s, span = self._s(t)
        p0, p1, v0, v1 = self._ends(span)
        s2 = s * s
        return ((6 * s2 - 6 * s)[:, None] * (p0 - p1) + (3 * s2 - 4 * s + 1)[:, None] * v0
                + (3 * s2 - 2 * s)[:, None] * v1) / span

    def rotation(self, t: np.ndarray) -> np.ndarray:
        s, _ = self._s(t)
        a, b = self.start, self.end
        dyaw = math.remainder(b.yaw - a.yaw, 2 * math.pi)
        return motion.ypr_matrix(a.yaw + s * dyaw, a.pitch + s * (b.pitch - a.pitch),
                                 a.roll + s * (b.roll - a.roll)) @ self.mount


class RadarRenderer:
    """One radar over one scene, rendered on demand from the vehicle's state.

    Thread-confined (one caller). :meth:`adapt` scales the density of a downward surface
    sample so that rendering meets ``budget_ms`` per frame (within [min_points, max_points]);
    forward scenes keep their scatterers.
    """

    def __init__(self, radar: RadarConfig, role: str, scene: DownScene | FrontScene,
                 rng: np.random.Generator, min_points: int = 150,
                 max_points: int = 2000, severity: float = 1.0,
                 impairments: Impairments | None = None) -> None:
        self.radar, self.role, self.scene, self.rng = radar, role, scene, rng
        self.synth = FmcwSynth(radar)
        self.adc = AdcStage(radar)
        self.imp = impairments or sample_impairments(rng, radar, severity)
        self.mount = motion.MOUNT_DOWN if role == "down" else motion.MOUNT_FRONT
        self.min_points, self.max_points = min_points, max_points
        self.last_ms = 0.0
        self._t_mid = float(self.synth.chirp_times_s[len(self.synth.chirp_times_s) // 2])

    def render(self, state: VehicleState, end: VehicleState | None = None) -> bytes:
        """Raw LVDS bytes of the frame that starts at ``state.t``: the motion extrapolated
        from ``state``, or, given the state at the frame's ``end``, interpolated between the
        two (:class:`Interpolated`)."""
        t0 = time.perf_counter()
        traj: Extrapolated | Interpolated = (Extrapolated(state, self.mount) if end is None
                                             else Interpolated(state, end, self.mount))
        groups = self.scene.scatterers(Pose.of(traj, state.t + self._t_mid))
        cube = self.synth.frame(traj, state.t, groups, self.imp)
        raw = self.adc.encode(cube, self.imp, self.rng)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return raw

    def adapt(self, budget_ms: float) -> None:
        """Resample a downward surface denser or sparser so the next frame meets the budget."""
        scene = self.scene
        if not isinstance(scene, DownScene) or self.last_ms <= 0 or budget_ms <= 0:
            return
        factor = min(1.5, max(0.6, math.sqrt(budget_ms / self.last_ms)))
        new = int(min(self.max_points, max(self.min_points, scene.n_ground * factor)))
        if abs(new - scene.n_ground) > 0.25 * scene.n_ground:
            scene.n_ground = new
            scene.resample()


class ClosedLoopRadars:
    """Both radars of a profile driven by the vehicle's true state (module docstring)."""

    def __init__(self, profile: Profile, surface: str = "carpet", layout: str = "open",
                 seed: int = 0, budget_ms: float = 6.0, min_points: int = 150,
                 max_points: int = 2000, front_scene: FrontScene | None = None,
                 down_scene: DownScene | None = None, severity: float = 1.0,
                 down_impairments: Impairments | None = None) -> None:
        self.profile = profile
        self.down_scene = down_scene
        self.down_impairments = down_impairments
        self.severity = severity
        self.rng = np.random.default_rng(seed)
        self.budget_ms = budget_ms
        self.min_points, self.max_points = min_points, max_points
        self.surface, self.layout = surface, layout
        self.front_scene = front_scene
        self.down: RadarRenderer | None = None
        self.front: RadarRenderer | None = None
        self._start_points = max(min_points, min(max_points, 400))

    @property
    def points(self) -> int:
        """Floor scatterers of the downward scene now."""
        return self._start_points if self.down is None else self.down.scene.n_ground  # type: ignore[union-attr]

    def step(self, state: VehicleState) -> tuple[bytes, bytes]:
        """Raw bytes of the downward and forward frames that start at ``state.t``."""
        if self.down is None:
            p = state.position
            scene = self.down_scene or make_down_scene(self.surface, self.rng,
                                                       self._start_points, center=(p[0], p[1]))
            self.down = RadarRenderer(self.profile.down, "down", scene, self.rng,
                                      self.min_points, self.max_points, self.severity,
                                      self.down_impairments)
        if self.front is None:
            if self.front_scene is None:
                start = Pose.of(Extrapolated(state, motion.MOUNT_FRONT), state.t)
                self.front_scene = make_front_scene(self.rng, start, self.layout, n_scale=0.3)
            self.front = RadarRenderer(self.profile.front, "front", self.front_scene, self.rng,
                                       severity=self.severity)
        down = self.down.render(state)
        front = self.front.render(state)
        # the down share of the budget, so that both radars together scale to meet it
        spent = self.down.last_ms + self.front.last_ms
        if spent > 0:
            self.down.adapt(self.budget_ms * self.down.last_ms / spent)
        return down, front

    @property
    def render_ms(self) -> tuple[float, float]:
        """Time the last frame of each radar took to synthesise (ms)."""
        return (self.down.last_ms if self.down else 0.0,
                self.front.last_ms if self.front else 0.0)
