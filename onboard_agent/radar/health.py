"""Input health of a radar stream: saturation, interference bursts and frozen data.

Checked on every assembled frame before any DSP; a frame that fails is not processed (the
pipelines send quality 0 / unknown obstacles and the agent raises an event):

- **saturation**: the fraction of ADC values at the rails of ``adc_bits`` (either I or Q of a
  complex sample at the largest or smallest code), recovered from the calibrated cube by
  dividing out each channel's factor (board RX sign x compRangeBiasAndRxChanPhase), exceeds
  ``max_saturated_fraction`` (0.1 %): clipped chirps put harmonics and intermodulation at
  false ranges and dopplers;
- **interference**: another FMCW radar crossing our chirp leaves a short burst in a few
  chirps. The scene changes a sample's magnitude little from one loop to the next (movers
  change their phase, not their amplitude; the leak and the floor are steady), so per
  sample time ``n`` the power summed over channels ``p[l, n]`` is compared with its median
  over the frame's loops; a sample above ``burst_ratio`` (10 dB) times that median (plus
  the frame's typical level / 1000, against empty samples) is a burst;
- **frozen**: a frame bit-identical to the previous one, or whose loops are all identical:
  live ADC noise never repeats, a stuck DMA or driver buffer does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard_agent.radar import kernels
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import RadarFrame, azimuth_permutation, channel_gains
from onboard_agent.radar.raw import adc_limits, cube_shape

HEALTH_KINDS: tuple[str, ...] = ("saturation", "interference", "frozen")


@dataclass(frozen=True)
class HealthLimits:
    """Thresholds of :class:`InputHealth`."""

    max_saturated_fraction: float = 1e-3  # of all ADC values (I and Q counted apart)
    burst_ratio: float = 10.0  # a sample's power over its median across loops (10 dB)


@dataclass(frozen=True)
class Health:
    """Result of one check: ``kind`` is "" (healthy) or one of :data:`HEALTH_KINDS`."""

    kind: str = ""
    reason: str = ""

    @property
    def ok(self) -> bool:
        return not self.kind


class InputHealth:
    """Per-stream checker (it remembers the previous frame for the frozen test)."""

    def __init__(self, radar: RadarConfig, role: str,
                 limits: HealthLimits | None = None) -> None:
        self.role = role
        self.limits = limits or HealthLimits()
        gains = channel_gains(radar, radar.board_spec)
        perm = azimuth_permutation(radar, radar.board_spec)
        if perm is not None:
            gains = gains[perm]
        # cube channel c = raw channel c times gains[c]; zero gains never reach a cube
        inv = 1.0 / np.where(gains == 0, 1.0, gains)
        self._inv = np.ascontiguousarray(np.stack([inv.real, inv.imag], axis=1), np.float32)
        lo, hi = adc_limits(radar.adc_bits)
        self._rails = (lo + 0.5, hi - 0.5)
        self._values_per_sample = 2 if radar.is_complex else 1
        self._bits = radar.adc_bits
        shape = cube_shape(radar)
        self._prev = np.zeros((shape[0], shape[1], 2 * shape[2]), np.float32)
        self._power = np.zeros((shape[0], shape[2]), np.float64)
        self._have_prev = False
        kernels.warm_up()

    def reset(self) -> None:
        self._have_prev = False

    def check(self, frame: RadarFrame) -> Health:
        """Health of ``frame`` (complex64 cube (loops, channels, samples))."""
        cube = frame.cube
        if (frame.has_gaps or not frame.complete or not isinstance(cube, np.ndarray)
                or cube.dtype != np.complex64 or cube.ndim != 3
                or cube.shape[1] != self._inv.shape[0]
                or not 1 <= cube.shape[0] <= self._prev.shape[0]
                or 2 * cube.shape[2] != self._prev.shape[2]):
            return Health()  # lost or malformed frames are the DSP's to report
        loops = cube.shape[0]
        prev = self._prev[:loops]
        power = self._power[:loops]
        had_prev = self._have_prev and loops == self._prev.shape[0]
        rails, same_prev, same_loops = kernels.health_pass(
            np.ascontiguousarray(cube).view(np.float32), self._inv, *self._rails, prev, power)
        self._have_prev = loops == self._prev.shape[0]
        if same_loops and loops > 1:
            if not cube[0].any():
                return Health()  # an all-zero (lost) frame: the DSP reports it
            return Health("frozen", f"{self.role} frame {frame.index}: all {loops} loops are "
                                    "identical (frozen data)")
        if same_prev and had_prev:
            return Health("frozen", f"{self.role} frame {frame.index}: identical to the "
                                    "previous frame (frozen data)")
        # a real-format cube's imaginary parts are 0, never at a rail
        fraction = rails / (cube.size * self._values_per_sample)
        if fraction > self.limits.max_saturated_fraction:
            return Health("saturation", f"{self.role} frame {frame.index}: {fraction:.2%} of "
                          f"ADC values at the {self._bits}-bit rails (limit "
                          f"{self.limits.max_saturated_fraction:.1%})")
        if loops >= 3:
            median = np.median(power, axis=0)  # (samples,)
            floor = 1e-3 * float(np.median(median))
            ratio = power / (median + floor + 1e-30)
            bursts = np.flatnonzero((ratio > self.limits.burst_ratio).any(axis=1))
            if bursts.size:
                db = 10 * np.log10(float(ratio.max()))
                return Health("interference", f"{self.role} frame {frame.index}: "
                              f"{bursts.size} loop(s) with a burst {db:.1f} dB over the "
                              f"frame's median (limit "
                              f"{10 * np.log10(self.limits.burst_ratio):.0f} dB; interference)")
        return Health()
