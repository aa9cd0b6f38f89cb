"""Altitude above ground from the downward cube.

Definition (the fast estimator and the plain reference compute the same thing):

1. boresight beam ``b[l, n] = sum_c cube[l, c, n]`` (coherent sum of all 12 channels);
2. static clutter handling: TX-RX leakage, radome and airframe returns sit at fixed ranges
   below ``min_altitude_m``; the Hann window keeps their sidelobes out of the search window,
   which starts at ``min_altitude_m``. Nothing is subtracted: the floor under a hovering
   drone is as static as the leakage, so removing the mean over loops (the artifact's
   choice) would remove the ground exactly when the vehicle holds position;
3. range profile ``p[r] = sum_l |sum_n w[n] b[l, n] exp(-2 pi j r n / N_s)|^2`` with a Hann
   window ``w``;
4. peak search over the bins between the minimum and maximum valid altitude, parabolic
   interpolation of ``ln p`` around the peak bin;
5. ``altitude = (k + delta) * range_resolution - range_bias`` (the SDK meaning of
   compRangeBiasAndRxChanPhase: bias = measured - true);
6. SNR = peak power over the (upper) median power of the search window; confidence rises
   linearly from 0 at ``min_snr_db`` to 1 at ``full_snr_db``. Valid when the SNR reaches
   ``min_snr_db`` and the altitude lies within [min_altitude_m, max_altitude_m].

A radar perfectly still over a still floor therefore still measures its altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from onboard_agent.dsp.kernels import range_power
from onboard_agent.radar.chirp import RadarConfig

MIN_ALTITUDE_M = 0.2
MIN_SNR_DB = 8.0
FULL_SNR_DB = 30.0


@dataclass(frozen=True)
class AltitudeEstimate:
    """Altitude above ground along the radar boresight (m), with its quality."""

    altitude_m: float
    confidence: float  # 0 (useless) .. 1
    snr_db: float
    valid: bool
    reason: str = ""  # why not valid; "" when valid


def invalid_altitude(reason: str) -> AltitudeEstimate:
    return AltitudeEstimate(math.nan, 0.0, math.nan, False, reason)


@dataclass(frozen=True)
class AltitudeLimits:
    """Validity limits of the altitude estimate."""

    min_altitude_m: float = MIN_ALTITUDE_M
    max_altitude_m: float | None = None  # None: the radar's usable range
    min_snr_db: float = MIN_SNR_DB
    full_snr_db: float = FULL_SNR_DB


def range_window(samples: int) -> np.ndarray:
    """Hann window over the ADC samples of one chirp (float64)."""
    return np.hanning(samples)


class AltitudeSearch:
    """Peak search, interpolation and validity over a range profile (shared by both paths)."""

    def __init__(self, radar: RadarConfig, limits: AltitudeLimits) -> None:
        self.range_resolution_m = radar.range_resolution_m
        self.range_bias_m = radar.range_bias_m
        self.limits = limits
        self.max_altitude_m = (
            radar.usable_range_m if limits.max_altitude_m is None else limits.max_altitude_m
        )
        dr, bias = self.range_resolution_m, self.range_bias_m
        lo = math.ceil((limits.min_altitude_m + bias) / dr - 1e-9)
        hi = math.floor((self.max_altitude_m + bias) / dr + 1e-9)
        self.first_bin = max(1, lo)
        self.last_bin = min(radar.samples - 2, hi)
        if self.first_bin > self.last_bin:
            raise ValueError(
                f"altitude limits {limits.min_altitude_m:g}..{self.max_altitude_m:g} m contain "
                f"no range bin of {dr:.3f} m"
            )
        self.bins_needed = self.last_bin + 2  # profile bins 0 .. last_bin + 1

    def estimate(self, power: np.ndarray) -> AltitudeEstimate:
        """Altitude from the range power profile ``power[r]`` (at least ``bins_needed`` bins)."""
        window = power[self.first_bin : self.last_bin + 1]
        k = self.first_bin + int(np.argmax(window))
        noise = float(np.partition(window, window.size // 2)[window.size // 2])
        peak = float(power[k])
        if not peak > 0.0 or not noise > 0.0:
            return invalid_altitude("no signal in the altitude range profile")
        y0 = math.log(peak)
        ym = math.log(max(float(power[k - 1]), peak * 1e-12))
        yp = math.log(max(float(power[k + 1]), peak * 1e-12))
        curv = ym - 2.0 * y0 + yp
        delta = 0.0 if curv >= 0.0 else min(0.5, max(-0.5, 0.5 * (ym - yp) / curv))
        alt = (k + delta) * self.range_resolution_m - self.range_bias_m
        snr_db = 10.0 * math.log10(peak / noise)
        lim = self.limits
        conf = min(1.0, max(0.0, (snr_db - lim.min_snr_db) / (lim.full_snr_db - lim.min_snr_db)))
        reason = ""
        if snr_db < lim.min_snr_db:
            reason = f"altitude SNR {snr_db:.1f} dB below the minimum {lim.min_snr_db:g} dB"
        elif alt < lim.min_altitude_m:
            reason = f"altitude {alt:.2f} m below the minimum {lim.min_altitude_m:g} m"
        elif alt > self.max_altitude_m:
            reason = f"altitude {alt:.2f} m above the maximum {self.max_altitude_m:.2f} m"
        return AltitudeEstimate(alt, conf if not reason else 0.0, snr_db, not reason, reason)


class AltitudeEstimator:
    """Fast altitude: range FFT of the windowed boresight, power summed over loops."""

    def __init__(self, radar: RadarConfig, limits: AltitudeLimits) -> None:
        self.search = AltitudeSearch(radar, limits)
        self.window = range_window(radar.samples).astype(np.float32)
        self._power = np.empty(self.search.bins_needed, dtype=np.float32)

    def estimate(self, windowed: np.ndarray) -> AltitudeEstimate:
        """Altitude from the boresight beam times :attr:`window`, complex (loops, samples);
        ``windowed`` is overwritten."""
        spectrum = scipy.fft.fft(windowed, axis=1, overwrite_x=True)
        range_power(spectrum.view(np.float32), self._power)
        return self.search.estimate(self._power)
