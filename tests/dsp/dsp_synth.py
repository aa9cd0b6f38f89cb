"""Synthetic radar cubes from point scatterers, for the DSP tests.

The phase model is that of docs/simulator.md (Physics model), evaluated at every ADC sample:
``x = a exp(j (2 pi S tau t'_n + 2 pi f0 tau - pi S tau^2))`` with the two-way delay
``tau = (2 |r(t)| - p_v . u(t)) / c`` of virtual channel ``v`` (far field in angle, exact in
range and time: the TDM slot offsets, the inter-frame gaps and range migration all come out
of ``t``). ``p_v`` are the board's ``virtual_positions()`` in half wavelengths of the
radar's centre wavelength, mapped to the array frame as x = column, y = row; the boresight is
+z. The cube is what cube assembly hands the DSP: calibrated, RX flips already undone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard_agent.radar.chirp import C, RadarConfig


@dataclass(frozen=True)
class Scatterer:
    """A point reflector in the array frame: position (m) at t = 0, velocity (m/s)."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: float = 100.0
    phase: float = 0.0


def at_angle(
    range_m: float,
    angle_deg: float,
    axis: str = "x",
    amplitude: float = 100.0,
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Scatterer:
    """A scatterer at ``range_m`` seen at ``angle_deg`` from boresight toward +x or +y."""
    s, c = float(np.sin(np.deg2rad(angle_deg))), float(np.cos(np.deg2rad(angle_deg)))
    pos = (range_m * s, 0.0, range_m * c) if axis == "x" else (0.0, range_m * s, range_m * c)
    return Scatterer(pos, velocity, amplitude)


def radial_velocity(s: Scatterer, v_r: float) -> Scatterer:
    """The same scatterer moving along its line of sight at ``v_r`` (m/s, > 0 receding)."""
    p = np.asarray(s.position)
    ux, uy, uz = (float(c) for c in v_r * p / np.linalg.norm(p))
    return Scatterer(s.position, (ux, uy, uz), s.amplitude, s.phase)


def frame_cube(
    radar: RadarConfig,
    scatterers: list[Scatterer],
    frame: int = 0,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Cube (loops, virtual channels, samples), complex64, of frame ``frame``."""
    board = radar.board_spec
    lam = radar.wavelength_m
    vpos = board.virtual_positions(radar.tx_order).astype(np.float64) * lam / 2.0
    pv = np.stack([vpos[:, 1], vpos[:, 0], np.zeros(len(vpos))], axis=1)  # (V, 3): x, y, z
    loops, ntx, nrx, ns = radar.loops_per_frame, radar.num_tx, radar.num_rx, radar.samples
    tc = radar.chirp_period_us * 1e-6
    slope = radar.slope_mhz_us * 1e12
    f0 = radar.start_freq_ghz * 1e9
    fs = radar.sample_rate_ksps * 1e3
    tn = radar.adc_start_us * 1e-6 + np.arange(ns) / fs  # time after the ramp start
    slot = np.repeat(np.arange(ntx), nrx)  # (V,)
    t = (
        frame * radar.frame_period_ms * 1e-3
        + (np.arange(loops)[:, None, None] * ntx + slot[None, :, None]) * tc
        + radar.idle_us * 1e-6
        + tn[None, None, :]
    )  # (loops, V, samples)
    cube = np.zeros(t.shape, dtype=np.complex128)
    for s in scatterers:
        p = np.asarray(s.position)[:, None, None, None] + np.asarray(s.velocity)[
            :, None, None, None
        ] * t[None]
        r = np.sqrt((p**2).sum(axis=0))
        u_dot_p = np.einsum("v,lvn->lvn", pv[:, 0], p[0] / r) + np.einsum(
            "v,lvn->lvn", pv[:, 1], p[1] / r
        )
        tau = (2.0 * r - u_dot_p) / C
        phase = 2 * np.pi * slope * tau * tn + 2 * np.pi * f0 * tau - np.pi * slope * tau**2
        cube += s.amplitude * np.exp(1j * (phase + s.phase))
    if noise_std > 0:
        rng = rng or np.random.default_rng(0)
        cube += noise_std * (rng.standard_normal(t.shape) + 1j * rng.standard_normal(t.shape))
    return cube.astype(np.complex64)


def frames(
    radar: RadarConfig,
    scatterers: list[Scatterer],
    count: int,
    noise_std: float = 0.0,
    seed: int = 0,
) -> list[np.ndarray]:
    """``count`` consecutive frames (0 .. count-1)."""
    rng = np.random.default_rng(seed)
    return [frame_cube(radar, scatterers, f, noise_std, rng) for f in range(count)]


def ground_line(
    height_m: float,
    velocity: tuple[float, float, float],
    axis: str = "x",
    max_angle_deg: float = 56.0,
    step_deg: float = 1.0,
    amplitude: float = 20.0,
    seed: int = 0,
) -> list[Scatterer]:
    """Rough-floor stand-in: scatterers on the plane z = h along one array axis, random
    phases, each moving with ``velocity`` (the floor's velocity relative to the radar)."""
    rng = np.random.default_rng(seed)
    out = []
    for a in np.arange(-max_angle_deg, max_angle_deg + 1e-9, step_deg):
        d = height_m * np.tan(np.deg2rad(a))
        pos = (d, 0.0, height_m) if axis == "x" else (0.0, d, height_m)
        out.append(Scatterer(pos, velocity, amplitude, float(rng.uniform(0, 2 * np.pi))))
    return out
