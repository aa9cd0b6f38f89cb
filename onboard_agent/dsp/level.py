"""The receiver's noise floor, so that the heatmaps do not depend on the absolute signal level.

A real board's level differs with its RX gain, antenna, unit, floor and height by tens of dB,
while the networks read heatmaps through fixed ln-power windows (``flow.log_power_range``,
:data:`onboard_agent.dsp.capon.CROP_LOG_RANGE`). With ``level = "noise"`` (the default of both
radars) each frame's window moves with the frame's own noise floor: the window holds where
the noise floor is that of the training data (:data:`TRAINING_NOISE_COUNTS`), and a frame
whose samples are all scaled by ``g`` gives the same heatmap (its noise floor and its returns
both move by ``2 ln g``) as long as the ADC neither clips nor drowns the noise in
quantisation.

The noise floor of a frame:

* downward: ``ln(median_r p[r] / L)`` over the altitude window's range bins of the boresight
  power profile ``p`` (summed over the frame's ``L`` loops) -- most of those bins hold no
  surface, and the median ignores the floor's return;
* forward: the :data:`NOISE_QUANTILE` quantile of the Capon map's ln power (most range-angle
  cells of a forward view are empty).

The reference (:class:`LevelReference`) is the same statistic of a noise-only frame
(:func:`noise_cube`, fixed seed, :data:`DOWN_REFERENCE_COUNTS` / :data:`FRONT_REFERENCE_COUNTS`)
through the same code for the same chirp, so a served cfg (another sample count, loops,
window or ADC width) gets its own reference without a table. The ADC's rounding noise does
not scale with the level; it is taken out of the frame's noise floor before the comparison,
so a weak frame's returns stay where they are in the window (their noise is then a little
higher: quantisation is real).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

TRAINING_NOISE_COUNTS = 9.0
"""Thermal noise (std per I and per Q, 16-bit ADC counts) of the median simulated radar unit
the shipped models were trained on (:func:`onboard_agent.sim.radar.adc.sample_impairments`:
uniform 4-14 counts)."""
DOWN_REFERENCE_COUNTS = TRAINING_NOISE_COUNTS * math.exp(0.56 / 2)
"""Noise of the noise-only frame whose downward statistic equals that of the median
training frame (11.9 counts): even at q10 of the altitude window the floor's range sidelobes
and multipath lift the statistic 0.53-0.58 ln above the receiver noise (median over simulated
floors, heights 0.5-2.5 m and speeds 0-0.5 m/s at every profile; per frame sd 0.45)."""
FRONT_REFERENCE_COUNTS = TRAINING_NOISE_COUNTS * math.exp(0.065 / 2)
"""The same for the forward map (9.3 counts: its q10 is 0.06-0.07 ln above a noise-only
map's, sd 0.06)."""
NOISE_QUANTILE = 0.1
"""Quantile of the forward Capon map taken as its noise floor. On simulated frames of every
front layout the 5 %, 10 % and 20 % quantiles lie 1.3-1.6 ln units above ``2 ln(noise
counts)`` whatever the scene (docs/dsp.md)."""
MAX_SHIFT_LN = 2.0 * math.log(10.0 ** (40.0 / 20.0))
"""Noise floors more than 40 dB from the reference are not followed further (a frame without
noise, e.g. a synthetic test cube, would otherwise move the window without bound)."""


QUANTISATION_CODES = 1.0 / math.sqrt(12.0)
"""Rounding noise of the ADC: std per I and per Q in codes (uniform over one code)."""


def noise_cube(loops: int, channels: int, samples: int, codes: float,
               seed: int = 0) -> np.ndarray:
    """Circular complex Gaussian noise, ``codes`` std per I and per Q: complex64
    (loops, channels, samples); deterministic for a seed."""
    rng = np.random.default_rng(seed)
    iq = rng.standard_normal((loops, channels, samples, 2), dtype=np.float32) * np.float32(codes)
    return iq.view(np.complex64)[..., 0]


def profile_noise_ln(power: np.ndarray, first_bin: int, last_bin: int, loops: int) -> float:
    """Downward noise floor: ln of the median of ``power[first_bin..last_bin]`` per loop."""
    window = np.asarray(power[first_bin : last_bin + 1], dtype=np.float64)
    median = float(np.partition(window, window.size // 2)[window.size // 2])
    return float(np.log(max(median, 1e-30) / loops))


def map_noise_ln(log_power: np.ndarray) -> float:
    """Forward noise floor: the :data:`NOISE_QUANTILE` quantile of a ln-power map."""
    flat = np.ravel(log_power)
    k = int(NOISE_QUANTILE * (flat.size - 1))
    return float(np.partition(flat, k)[k])


@dataclass(frozen=True)
class LevelReference:
    """Where a radar's window holds, for one chirp: the noise-floor statistic of a noise-only
    frame at the reference noise (``reference_ln``) and of the ADC's rounding noise alone
    (``quantisation_ln``), both through the processor's own code (ln power)."""

    reference_ln: float
    quantisation_ln: float

    @classmethod
    def measure(cls, statistic: Callable[[np.ndarray], float], shape: tuple[int, int, int],
                reference_counts: float, adc_bits: int) -> LevelReference:
        """``statistic`` of noise-only cubes of ``shape`` (loops, channels, samples):
        ``reference_counts`` at the 16-bit scale (``2 ** (adc_bits - 16)`` of that in codes)
        and the rounding noise."""
        codes = reference_counts * 2.0 ** (adc_bits - 16)
        return cls(statistic(noise_cube(*shape, codes)),
                   statistic(noise_cube(*shape, QUANTISATION_CODES)))

    def shift(self, noise_ln: float) -> float:
        """How far (ln power) a frame's window moves: the frame's noise floor less the ADC's
        rounding noise (which does not scale with the level), minus the reference, within
        +-:data:`MAX_SHIFT_LN`; 0 when not finite."""
        excess = noise_ln - self.quantisation_ln
        share = -math.expm1(-excess) if excess > 0 else 0.0  # of the floor that is not rounding
        shift = noise_ln + math.log(max(share, 1e-4)) - self.reference_ln
        if not math.isfinite(shift):
            return 0.0
        return min(MAX_SHIFT_LN, max(-MAX_SHIFT_LN, shift))
