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

from dataclasses import replace

import numpy as np

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import CubeAssembler, channel_gains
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


def reconfigured(unit: Impairments, was: RadarConfig, radar: RadarConfig) -> Impairments:
    """The same radar unit (``unit``, drawn for cfg ``was``) under cfg ``radar``: a board
    keeps its noise, channel, receiver and antenna errors when it is sent another cfg. What
    the cfg's compRangeBiasAndRxChanPhase corrects moves the residuals: the range bias stays
    the unit's own offset from the new bias, and each channel's true response
    (``channel_error / comp``) stays the board's under the new phase compensation (a channel
    the old cfg zeroed keeps its residual)."""
    if radar.num_virtual != was.num_virtual:
        raise ValueError(f"a unit of {was.num_virtual} virtual channels cannot run a cfg of "
                         f"{radar.num_virtual}")
    error = unit.channel_error
    if error is not None and radar.rx_phase_comp != was.rx_phase_comp:
        new, old = channel_gains(radar, radar.board_spec), channel_gains(was, was.board_spec)
        error = error * np.divide(new, old, out=np.ones_like(new), where=old != 0)
    elif radar.range_bias_m == was.range_bias_m:
        return unit
    return replace(unit, channel_error=error,
                   range_bias_m=radar.range_bias_m + unit.range_bias_m - was.range_bias_m)


class AdcStage:
    """Turns physical cubes of one RadarConfig into raw LVDS frame bytes."""

    def __init__(self, radar: RadarConfig) -> None:
        self.radar = radar
        self.assembler = CubeAssembler(radar)
        self._scale = 2.0 ** (radar.adc_bits - 16)

    def codes(self, cube: np.ndarray, imp: Impairments, rng: np.random.Generator
              ) -> np.ndarray:
        """Physical cube -> un-rounded ADC values (complex, ``adc_bits`` scale): the board's
        raw values, then the receiver-chain errors of ``imp`` (LO phase noise per chirp,
        thermal noise, IQ imbalance, DC offset per RX), in the order a receiver makes them."""
        adc = self.assembler.to_adc(cube, saturate=False)
        r = self.radar
        if imp.phase_noise_deg > 0:  # one LO: the same phase error on every RX of a chirp
            phi = np.radians(imp.phase_noise_deg) * rng.standard_normal(
                (r.loops_per_frame, r.num_tx))
            rot = np.exp(1j * np.repeat(phi, r.num_rx, axis=1)).astype(np.complex64)
            adc = adc * rot[:, :, None]
        if imp.noise_counts > 0:
            noise = rng.standard_normal((*adc.shape, 2), dtype=np.float32)
            adc = adc + noise.view(np.complex64)[..., 0] * np.float32(imp.noise_counts)
        if r.is_complex and (imp.iq_gain_db is not None or imp.iq_phase_deg is not None):
            g = 10 ** (_per_rx(imp.iq_gain_db, r) / 20)
            ph = np.radians(_per_rx(imp.iq_phase_deg, r))
            i, q = adc.real, adc.imag
            q_out = g[None, :, None] * (q * np.cos(ph)[None, :, None]
                                        - i * np.sin(ph)[None, :, None])
            adc = (i + 1j * q_out).astype(np.complex64)
        if imp.dc_offset is not None:
            adc = adc + _per_rx(imp.dc_offset, r).astype(np.complex64)[None, :, None]
        return adc * np.float32(self._scale)

    def encode(self, cube: np.ndarray, imp: Impairments, rng: np.random.Generator) -> bytes:
        """Physical cube -> the frame's raw bytes (rounded, saturated, hardware layout)."""
        return encode_frame(self.codes(cube, imp, rng), self.radar)


def _per_rx(values: np.ndarray | None, radar: RadarConfig) -> np.ndarray:
    """Per-RX values (num_rx,) spread over the virtual channels (TX slot major), 0 if None."""
    if values is None:
        return np.zeros(radar.num_virtual)
    return np.tile(np.asarray(values), radar.num_tx)
