"""The receiver back end: hardware impairments, thermal noise, ADC quantisation, raw bytes.

A physical cube from :class:`~onboard_agent.sim.radar.fmcw.FmcwSynth` (calibrated domain, ADC
counts at the 16-bit scale) goes through the inverse of the cube assembly (board RX
inversions such as the ODS RX1/RX2 flip, and ``1 / comp`` of the cfg's
compRangeBiasAndRxChanPhase, :meth:`CubeAssembler.to_adc`), gets circular complex Gaussian
thermal noise, is scaled to the cfg's ADC width (12/14-bit codes are 16x/4x coarser) and is
rounded and saturated by :func:`onboard_agent.radar.raw.encode_frame` into the LVDS bytes the
DCA1000 would deliver. Decoding those bytes with the project's own reader therefore returns
the simulated scene through the exact hardware path.
"""

from __future__ import annotations

import numpy as np

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.raw import encode_frame
from onboard_agent.sim.radar.fmcw import Impairments


def sample_impairments(rng: np.random.Generator, radar: RadarConfig,
                       severity: float = 1.0) -> Impairments:
    """A random radar unit: noise 4-14 counts, channel residuals (gain sd 0.5 dB, phase sd 4
    deg, times ``severity``), range bias equal to the cfg's (what calibration measured) plus
    a few mm, unit gain +-2 dB."""
    v = radar.num_virtual
    gain = 10 ** (rng.normal(0, 0.5 * severity, v) / 20)
    phase = np.radians(rng.normal(0, 4.0 * severity, v))
    return Impairments(
        noise_counts=float(rng.uniform(4.0, 14.0)),
        channel_error=gain * np.exp(1j * phase),
        range_bias_m=radar.range_bias_m + float(rng.normal(0, 0.005 * severity)),
        gain_db=float(rng.uniform(-2, 2) * severity),
    )


class AdcStage:
    """Turns physical cubes of one RadarConfig into raw LVDS frame bytes."""

    def __init__(self, radar: RadarConfig) -> None:
        self.radar = radar
        self.assembler = CubeAssembler(radar)
        self._scale = 2.0 ** (radar.adc_bits - 16)

    def codes(self, cube: np.ndarray, noise_counts: float, rng: np.random.Generator
              ) -> np.ndarray:
        """Physical cube -> un-rounded ADC values (complex, ``adc_bits`` scale) with noise."""
        adc = self.assembler.to_adc(cube, saturate=False)
        if noise_counts > 0:
            noise = rng.standard_normal((*adc.shape, 2), dtype=np.float32)
            adc = adc + noise.view(np.complex64)[..., 0] * np.float32(noise_counts)
        return adc * np.float32(self._scale)

    def encode(self, cube: np.ndarray, noise_counts: float, rng: np.random.Generator) -> bytes:
        """Physical cube -> the frame's raw bytes (rounded, saturated, hardware layout)."""
        return encode_frame(self.codes(cube, noise_counts, rng), self.radar)

