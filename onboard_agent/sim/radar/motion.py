"""Radar trajectories with high-rate ground truth: hand-held sweeps and flight-like motion.

World frame: NED (x north, y east, z down), floor at z = 0 (the simulated PX4's frame).
A trajectory is sampled every ``dt`` s (1 kHz by default) and linearly interpolated; the
vehicle's attitude is yaw-pitch-roll (ZYX, rad); the radar's mounting on the vehicle is a fixed
rotation whose columns are the radar axes (array col, array row, boresight) in the body
frame (forward, right, down). Speeds stay within ``v_limit`` (m/s, horizontal) and heights
within [``ALT_MIN``, ``ALT_MAX``] m. Flight-like trajectories tilt the vehicle with its
acceleration (pitch = -atan(a_forward / g), roll = atan(a_right / g)).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

G = 9.80665
ALT_MIN = 0.3
ALT_MAX = 3.0
DT = 1e-3

MOUNT_DOWN = np.eye(3)
"""Downward radar: array col = body forward, row = body right, boresight = body down."""
MOUNT_FRONT = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Forward radar: array col = body right, row = body down, boresight = body forward."""


def ypr_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Body->world rotations (T,3,3) from ZYX Euler angles (rad)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((*np.shape(yaw), 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


@dataclass(frozen=True)
class SampledTrajectory:
    """Ground truth on a uniform time grid ``t`` (s): position and velocity (T,3) NED m, m/s;
    yaw, pitch, roll (T,) rad; ``mount`` the radar-in-body rotation."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    mount: np.ndarray

    def _interp(self, t: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.interp(t, self.t, a)

    def position(self, t: np.ndarray) -> np.ndarray:
        return np.stack([self._interp(t, self.pos[:, k]) for k in range(3)], axis=-1)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return np.stack([self._interp(t, self.vel[:, k]) for k in range(3)], axis=-1)

    def rotation(self, t: np.ndarray) -> np.ndarray:
        yaw = self._interp(t, np.unwrap(self.yaw))
        return ypr_matrix(yaw, self._interp(t, self.pitch), self._interp(t, self.roll)) @ (
            self.mount
        )

    def altitude(self, t: np.ndarray) -> np.ndarray:
        """Height above the floor, m."""
        return -self._interp(t, self.pos[:, 2])

    def array_velocity(self, t: np.ndarray) -> np.ndarray:
        """Velocity over the ground in the radar frame (T,3): (along col, along row, bore)."""
        return np.einsum("tk,tkj->tj", self.velocity(t), self.rotation(t))


def _ou(rng: np.random.Generator, n: int, sigma: float, tau: float) -> np.ndarray:
    """Ornstein-Uhlenbeck process sampled every DT s (stationary std ``sigma``)."""
    a = math.exp(-DT / tau)
    w = rng.normal(0.0, sigma * math.sqrt(1 - a * a), n)
    w[0] = rng.normal(0.0, sigma)
    return np.asarray(lfilter([1.0], [1.0, -a], w))


def _lowpass(x: np.ndarray, tau: float) -> np.ndarray:
    a = math.exp(-DT / tau)
    zi = a * x[:1]
    y, _ = lfilter([1 - a], [1.0, -a], x, axis=0, zi=zi)
    return np.asarray(y)


def _limit_speed(v: np.ndarray, v_limit: float) -> np.ndarray:
    sp = np.hypot(v[:, 0], v[:, 1])
    f = np.minimum(1.0, v_limit / np.maximum(sp, 1e-9))
    out = v.copy()
    out[:, :2] *= f[:, None]
    return out


def _altitude(rng: np.random.Generator, n: int, h0: float, amp: float) -> np.ndarray:
    t = np.arange(n) * DT
    f = rng.uniform(0.1, 0.6)
    h = h0 + amp * np.sin(2 * math.pi * f * t + rng.uniform(0, 2 * math.pi))
    return np.clip(h, ALT_MIN, ALT_MAX)


def _assemble(
    rng: np.random.Generator,
    v_xy: np.ndarray,
    h: np.ndarray,
    yaw: np.ndarray,
    tilt_from_accel: bool,
    tilt_noise_rad: float,
    start_xy: np.ndarray,
    mount: np.ndarray,
) -> SampledTrajectory:
    n = len(h)
    t = np.arange(n) * DT
    vz = -np.gradient(h, DT)
    vel = np.column_stack([v_xy, vz])
    pos = np.empty((n, 3))
    pos[:, :2] = start_xy + np.cumsum(v_xy, axis=0) * DT - v_xy[0] * DT
    pos[:, 2] = -h
    pitch = _ou(rng, n, tilt_noise_rad, 0.4)
    roll = _ou(rng, n, tilt_noise_rad, 0.4)
    if tilt_from_accel:
        acc = np.gradient(_lowpass(v_xy, 0.25), DT, axis=0)
        c, s = np.cos(yaw), np.sin(yaw)
        a_fwd = c * acc[:, 0] + s * acc[:, 1]
        a_right = -s * acc[:, 0] + c * acc[:, 1]
        pitch = pitch - np.arctan(a_fwd / G)
        roll = roll + np.arctan(a_right / G)
    return SampledTrajectory(t, pos, vel, yaw, pitch, roll, mount)


def hand_sweep(rng: np.random.Generator, seconds: float, v_limit: float,
               altitude: float | None = None, mount: np.ndarray = MOUNT_DOWN
               ) -> SampledTrajectory:
    """Hand-held sweep over a surface (the paper's data collection): back-and-forth along a
    random direction, wandering sideways, slowly changing height, yaw and hand tilt."""
    n = max(2, int(round(seconds / DT)) + 1)
    t = np.arange(n) * DT
    phi = rng.uniform(0, 2 * math.pi)
    amp = rng.uniform(0.15, 0.95) * v_limit
    f = rng.uniform(0.25, 1.2)
    along = amp * np.sin(2 * math.pi * f * t + rng.uniform(0, 2 * math.pi))
    across = _ou(rng, n, 0.2 * v_limit, 0.8)
    v = np.column_stack([
        along * math.cos(phi) - across * math.sin(phi),
        along * math.sin(phi) + across * math.cos(phi),
    ])
    v = _limit_speed(v, v_limit)
    h0 = altitude if altitude is not None else rng.uniform(ALT_MIN + 0.1, ALT_MAX - 0.2)
    h = _altitude(rng, n, h0, rng.uniform(0.0, 0.15) * h0)
    yaw = rng.uniform(-math.pi, math.pi) + np.cumsum(_ou(rng, n, 0.4, 1.0)) * DT
    return _assemble(rng, v, h, yaw, False, math.radians(rng.uniform(1, 8)),
                     rng.uniform(-5, 5, 2), mount)


def hover(rng: np.random.Generator, seconds: float, v_limit: float,
          altitude: float | None = None, mount: np.ndarray = MOUNT_DOWN) -> SampledTrajectory:
    """Flight-like hover with drift: small random velocities (OU). Half the hovers drift
    with std 0.05-0.3 m/s, half hold almost still (std 3-50 mm/s, log-uniform): a vehicle
    holding position spends its time below one doppler bin (v_res 18-42 mm/s), and the flow
    model must learn that an almost empty heatmap means "not moving"."""
    n = max(2, int(round(seconds / DT)) + 1)
    drift = rng.uniform(0.05, 0.3) if rng.uniform() < 0.5 else math.exp(
        rng.uniform(math.log(0.003), math.log(0.05)))
    s = min(drift, 0.5 * v_limit)
    v = _limit_speed(np.column_stack([_ou(rng, n, s, 1.0), _ou(rng, n, s, 1.0)]), v_limit)
    h0 = altitude if altitude is not None else rng.uniform(ALT_MIN + 0.1, ALT_MAX - 0.2)
    h = _altitude(rng, n, h0, rng.uniform(0.0, 0.05) * h0)
    yaw = rng.uniform(-math.pi, math.pi) + np.cumsum(_ou(rng, n, 0.1, 2.0)) * DT
    return _assemble(rng, v, h, yaw, True, math.radians(0.5), rng.uniform(-5, 5, 2), mount)


def velocity_steps(rng: np.random.Generator, seconds: float, v_limit: float,
                   altitude: float | None = None, mount: np.ndarray = MOUNT_DOWN
                   ) -> SampledTrajectory:
    """Flight-like velocity steps: a new random setpoint every 0.4-2 s, first-order response
    (time constant 0.2-0.5 s)."""
    n = max(2, int(round(seconds / DT)) + 1)
    target = np.zeros((n, 2))
    i = 0
    while i < n:
        j = min(n, i + int(rng.uniform(0.4, 2.0) / DT))
        sp = rng.uniform(0.0, 0.95) * v_limit
        ang = rng.uniform(0, 2 * math.pi)
        target[i:j] = (sp * math.cos(ang), sp * math.sin(ang))
        i = j
    v = _limit_speed(_lowpass(target, rng.uniform(0.2, 0.5)), v_limit)
    h0 = altitude if altitude is not None else rng.uniform(ALT_MIN + 0.1, ALT_MAX - 0.2)
    h = _altitude(rng, n, h0, rng.uniform(0.0, 0.1) * h0)
    yaw = np.full(n, rng.uniform(-math.pi, math.pi))
    return _assemble(rng, v, h, yaw, True, math.radians(0.5), rng.uniform(-5, 5, 2), mount)


def turns(rng: np.random.Generator, seconds: float, v_limit: float,
          altitude: float | None = None, mount: np.ndarray = MOUNT_DOWN) -> SampledTrajectory:
    """Flight-like turns: forward flight at constant speed while yawing (0.2-1 rad/s)."""
    n = max(2, int(round(seconds / DT)) + 1)
    rate = rng.uniform(0.2, 1.0) * rng.choice([-1.0, 1.0])
    yaw = rng.uniform(-math.pi, math.pi) + rate * np.arange(n) * DT
    sp = rng.uniform(0.2, 0.9) * v_limit
    v = np.column_stack([sp * np.cos(yaw), sp * np.sin(yaw)])
    h0 = altitude if altitude is not None else rng.uniform(ALT_MIN + 0.1, ALT_MAX - 0.2)
    h = _altitude(rng, n, h0, rng.uniform(0.0, 0.05) * h0)
    return _assemble(rng, v, h, yaw, True, math.radians(0.5), rng.uniform(-5, 5, 2), mount)


def constant(velocity: tuple[float, float, float], altitude: float, seconds: float,
             yaw: float = 0.0, mount: np.ndarray = MOUNT_DOWN) -> SampledTrajectory:
    """Straight, level motion at a fixed NED velocity (m/s) from (0, 0, -altitude)."""
    n = max(2, int(round(seconds / DT)) + 1)
    t = np.arange(n) * DT
    v = np.tile(np.asarray(velocity, dtype=float), (n, 1))
    pos = np.column_stack([v[:, 0] * t, v[:, 1] * t, -altitude + v[:, 2] * t])
    z = np.zeros(n)
    return SampledTrajectory(t, pos, v, z + yaw, z, z, mount)


MotionFn = Callable[..., SampledTrajectory]
MOTIONS: dict[str, MotionFn] = {
    "sweep": hand_sweep,
    "hover": hover,
    "steps": velocity_steps,
    "turns": turns,
}
