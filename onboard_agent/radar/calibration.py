"""Board calibration from a capture of a corner reflector at boresight (offline).

The procedure of TI's ``measureRangeBiasAndRxChanPhase`` (mmWave SDK 3.x), run on recorded raw
ADC data instead of in the firmware:

1. every frame is decoded to raw ADC codes and the board's RX sign flips are undone (cube
   assembly steps 1-2; the cfg's own compensation is *not* applied: a raw capture carries
   uncompensated samples whatever the cfg said);
2. the chirps of each virtual channel are averaged over all loops and frames (the reflector
   and the radar are static), Hann-windowed, and their spectra evaluated on a grid 64 times
   finer than the range bins;
3. the reflector is the strongest local maximum of the power summed over channels within
   ``reflector_range_m +- search_window_m / 2``; its range ``R_est`` is the parabolic peak
   of ``ln`` power on the fine grid, and ``rangeBias = R_est - reflector_range_m`` (the SDK
   subtracts it: bias = measured - true);
4. ``X_v`` = each channel's spectrum at the peak frequency; the coefficient of channel
   (TXphys, RXphys) is ``conj(X_v) min_v |X_v| / |X_v|^2`` (the SDK's normalisation: all
   channels equal to the weakest after compensation, every coefficient at most 1), times
   one common phase factor that makes the coefficient of the first chirp's first RX real and
   positive. The SDK leaves that common phase at whatever the reflector's distance gives; it
   changes nothing downstream (angles and powers see relative phases only), and removing it
   makes two calibrations of one board comparable number by number.

Coefficients are indexed ``TXphys * 4 + RXphys`` through the chirp order (docs/radar-io.md,
Calibrating a board);
channels the cfg does not enable keep 1 + 0j.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from onboard_agent.errors import UserError
from onboard_agent.radar.chirp import IDENTITY_PHASE_COMP, RadarConfig
from onboard_agent.radar.raw import decode_frame
from onboard_agent.radar.receiver import RawFrame

OVERSAMPLE = 64  # fine spectrum grid: range bin / 64
MIN_SNR_DB = 20.0  # the reflector peak over the median of the range profile


@dataclass(frozen=True)
class Calibration:
    """A measured compRangeBiasAndRxChanPhase: range bias (m) and 12 (re, im) pairs."""

    range_bias_m: float
    rx_phase_comp: tuple[float, ...]
    measured_range_m: float
    snr_db: float
    frames: int

    def cfg_line(self) -> str:
        """The cfg line, as ``measureRangeBiasAndRxChanPhase`` prints it."""
        nums = " ".join(f"{v:.5f}" for v in self.rx_phase_comp)
        return f"compRangeBiasAndRxChanPhase {self.range_bias_m:.4f} {nums}"

    def apply(self, radar: RadarConfig) -> RadarConfig:
        """``radar`` with this calibration."""
        return radar.model_copy(update={"range_bias_m": self.range_bias_m,
                                        "rx_phase_comp": self.rx_phase_comp})


def mean_chirps(frames: Iterable[RawFrame], radar: RadarConfig) -> tuple[np.ndarray, int]:
    """Sign-corrected raw chirps averaged over loops and complete frames: complex128
    (virtual, samples), and the number of frames used (frames with gaps are skipped)."""
    signs = radar.board_spec.rx_phase_signs()
    chan_sign = np.tile(np.asarray([signs[r] for r in radar.rx_indices], dtype=np.float64),
                        radar.num_tx)
    total = np.zeros((radar.num_virtual, radar.samples), dtype=np.complex128)
    used = 0
    for raw in frames:
        if raw.zero_filled_bytes or not raw.complete:
            continue
        total += decode_frame(raw.data, radar).mean(axis=0, dtype=np.complex128)
        used += 1
    if used == 0:
        raise UserError("calibrate: the capture has no complete frame without gaps")
    return total / used * chan_sign[:, None], used


def measure(frames: Iterable[RawFrame], radar: RadarConfig, reflector_range_m: float,
            search_window_m: float = 0.2) -> Calibration:
    """Range bias and channel coefficients from frames of a reflector at boresight."""
    dr = radar.range_resolution_m
    if not 0 < reflector_range_m < radar.max_range_m:
        raise UserError(f"--reflector-range {reflector_range_m:g} m: must lie inside the "
                        f"radar's range 0..{radar.max_range_m:.2f} m")
    if search_window_m < 2 * dr:
        raise UserError(f"--search-window {search_window_m:g} m: must span at least two range "
                        f"bins (2 x {dr:.3f} m)")
    chirps, used = mean_chirps(frames, radar)
    ns = radar.samples
    window = np.hanning(ns)
    n_fine = ns * OVERSAMPLE
    spectra = np.fft.fft(chirps * window, n=n_fine, axis=1)  # (virtual, fine bins)
    power = (np.abs(spectra) ** 2).sum(axis=0)
    fine_dr = dr / OVERSAMPLE
    lo = max(1, math.ceil((reflector_range_m - search_window_m / 2) / fine_dr))
    hi = min(n_fine // 2 - 2, math.floor((reflector_range_m + search_window_m / 2) / fine_dr))
    seg = power[lo : hi + 1]
    peaks = (seg > power[lo - 1 : hi]) & (seg >= power[lo + 1 : hi + 2])
    if not peaks.any():
        raise UserError(
            f"calibrate: no reflector peak within {reflector_range_m:g} +- "
            f"{search_window_m / 2:g} m; check --reflector-range and --search-window"
        )
    k = lo + int(np.argmax(np.where(peaks, seg, 0.0)))
    ym, y0, yp = np.log(power[k - 1 : k + 2])
    curv = ym - 2 * y0 + yp
    delta = 0.5 * (ym - yp) / curv if curv < 0 else 0.0
    f_bins = (k + delta) / OVERSAMPLE  # peak frequency in range bins
    coarse = power[:: OVERSAMPLE][: ns // 2]
    snr_db = 10 * math.log10(float(power[k]) / float(np.median(coarse)))
    if snr_db < MIN_SNR_DB:
        raise UserError(f"calibrate: the reflector peak at {f_bins * dr:.3f} m is "
                        f"{snr_db:.1f} dB over the noise, below the {MIN_SNR_DB:g} dB needed")
    steer = np.exp(-2j * np.pi * f_bins * np.arange(ns) / ns)
    x = (chirps * window) @ steer  # each channel's spectrum at the peak (virtual,)
    mag = np.abs(x)
    coef = np.conj(x) * mag.min() / mag**2
    coef *= np.exp(-1j * np.angle(coef[0]))
    comp = np.asarray(IDENTITY_PHASE_COMP, dtype=np.float64).reshape(12, 2)
    for slot, mask in enumerate(radar.tx_order):
        tx = mask.bit_length() - 1
        for i, rx in enumerate(radar.rx_indices):
            c = coef[slot * radar.num_rx + i]
            comp[tx * 4 + rx] = (c.real, c.imag)
    measured = f_bins * dr
    return Calibration(measured - reflector_range_m, tuple(float(v) for v in comp.ravel()),
                       measured, snr_db, used)
