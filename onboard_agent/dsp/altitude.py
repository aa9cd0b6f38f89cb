"""Altitude above ground from the downward cube.

Definition (the fast estimator and the plain reference compute the same thing):

1. boresight beam ``b[l, n] = sum_c cube[l, c, n]`` (coherent sum of all 12 channels);
2. static clutter handling: TX-RX leakage, DC, radome and airframe returns sit at fixed
   ranges below ``min_altitude_m`` and the search window starts there. Nothing is subtracted:
   the floor under a hovering drone is as static as the leakage, so removing the mean over
   loops (the artifact's choice) would remove the ground exactly when the vehicle holds
   position. Instead the leak's Hann sidelobes are masked (step 4);
3. range profile ``p[r] = sum_l |sum_n w[n] b[l, n] exp(-2 pi j r n / N_s)|^2`` with a Hann
   window ``w``;
4. candidates are the bins between the minimum and maximum valid altitude that are local
   maxima of ``p`` (``p[k] > p[k-1]``, ``p[k] >= p[k+1]``: the monotonic skirt of a leak
   below the window is never a peak) and rise above the sidelobe mask of the bins below the
   window, ``mask[k] = SIDELOBE_MARGIN * max(max_j p[j] env(d), P env(d_0))`` over ``j <
   first bin`` with ``d`` the circular distance ``min(k - j, N_s - k + j)`` (the DFT wraps
   around), ``env(d) = min(1, 1 / (pi d (d^2 - 1)))^2``, the envelope of the Hann window's
   power response ``|sinc(d) / (1 - d^2)|^2`` at ``d`` bins from its peak (first sidelobe
   -31.5 dB at 2.5 bins); ``P`` is the total power of the bins below the window, taken as one
   source half a bin below the window (``d_0 = min(k - first + 1/2, N_s - k - 1/2)``) within
   its main lobe (``d_0 < 2``, else 0), since several coherent static returns can null one
   another's sampled bins there. The strongest
   candidate wins; parabolic interpolation of ``ln p`` around it;
5. the floor's own extent: a rough floor seen by the wide ODS beam returns from every angle
   out to tens of degrees, so its power lies from the vertical range ``h`` outwards and the
   profile's peak sits at the slant range of the dominant angles, not at ``h`` (measured on
   carpet: +4 cm at 1 m, +5-7 cm at 2-2.6 m; PX4 SITL saw the radar read 5 % long). With
   ``q[r] = max(p[r] - noise, 0)`` over the bins ``k - 2 .. k + 4`` around the peak bin
   ``k``, the centroid ``c`` of ``q`` is ``h`` plus the mean extent of the return and its
   variance is the Hann kernel's variance ``v_K`` (for a point at ``c``, same bins) plus the
   extent's; a return that decays exponentially from ``h`` has mean extent = its standard
   deviation, so ``h = c - sqrt(max(var - v_K, 0))`` in bins. A specular floor (a point) gives
   ``c`` itself. What is subtracted is the larger of the noise median and the leak's
   sidelobe envelope (step 4's mask without its margin). Within 4 bins of the window's
   start (below about 0.5 m, where the leakage skirt shares the bins) and at its far end the
   parabolic peak ``k + delta`` (``ln p`` around ``k``) is used;
   ``altitude = bins * range_resolution - range_bias`` (the SDK meaning of
   compRangeBiasAndRxChanPhase: bias = measured - true);
6. SNR = peak power over the (upper) median power of the search window; confidence rises
   linearly from 0 at ``min_snr_db`` to 1 at ``full_snr_db``. Valid when a candidate exists,
   its SNR reaches ``min_snr_db`` and the altitude lies within [min_altitude_m,
   max_altitude_m].

A radar perfectly still over a still floor therefore still measures its altitude.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from onboard_agent.dsp.kernels import range_power
from onboard_agent.radar.chirp import RadarConfig

MIN_ALTITUDE_M = 0.2
MIN_SNR_DB = 8.0
FULL_SNR_DB = 30.0
# A candidate must exceed the leakage's Hann sidelobe envelope by this power ratio (6 dB):
# it covers a leak between bins (the sampled bins under-read its peak by up to 1.4 dB) and
# leaks that are not pure tones.
SIDELOBE_MARGIN = 4.0
SPREAD_BEFORE, SPREAD_AFTER = 2, 4  # bins before / after the peak of the extent correction
_SPREAD_BINS = np.arange(-SPREAD_BEFORE, SPREAD_AFTER + 1, dtype=np.float64)  # from the peak


def hann_sidelobe_envelope(d: np.ndarray) -> np.ndarray:
    """Upper envelope of the Hann window's power response ``d`` bins from its peak (<= 1)."""
    d = np.abs(np.asarray(d, dtype=np.float64))
    with np.errstate(divide="ignore"):
        amp = np.where(d > 1.0, 1.0 / (np.pi * d * (d * d - 1.0)), 1.0)
    return np.minimum(1.0, amp) ** 2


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
        self.noise_power = 0.0  # median power of the window in the last estimate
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
        # profile bins 0 .. last_bin + SPREAD_AFTER (the extent correction's window)
        self.bins_needed = min(self.last_bin + SPREAD_AFTER + 1, radar.samples)
        self._kernel_var = hann_kernel_variance(radar.samples)
        ks = np.arange(self.first_bin, self.last_bin + 1)
        js = np.arange(self.first_bin)
        # (first_bin, window) sidelobe weights of every bin below the window; the DFT is
        # circular, so a leak near bin 0 also has sidelobes just below bin N_s (the far end)
        d = ks[None, :] - js[:, None]
        d = np.minimum(d, radar.samples - d)
        self._mask_weights = SIDELOBE_MARGIN * hann_sidelobe_envelope(d)
        # within the main lobe (2 bins) of a source just below the window, all the power
        # below it as one source half a bin below it: coherent leaks, DC and airframe returns
        # can null each other's sampled bins there, so no single bin bounds their skirt
        # (hypothesis found one reading 0.22 m, valid); beyond, the sidelobes are per bin
        d_all = np.minimum(ks - self.first_bin + 0.5, radar.samples - ks - 0.5)
        self._mask_all = np.where(d_all < 2.0,
                                  SIDELOBE_MARGIN * hann_sidelobe_envelope(d_all), 0.0)

    def estimate(self, power: np.ndarray) -> AltitudeEstimate:
        """Altitude from the range power profile ``power[r]`` (at least ``bins_needed`` bins)."""
        lo, hi = self.first_bin, self.last_bin
        p = power[: hi + 2].astype(np.float64)
        window = p[lo : hi + 1]
        noise = float(np.partition(window, window.size // 2)[window.size // 2])
        self.noise_power = noise  # the level reference reads it (dsp/level.py)
        if not float(window.max()) > 0.0 or not noise > 0.0:
            return invalid_altitude("no signal in the altitude range profile")
        mask = np.maximum((p[:lo, None] * self._mask_weights).max(axis=0),
                          float(p[:lo].sum()) * self._mask_all)
        peaks = (window > p[lo - 1 : hi]) & (window >= p[lo + 1 : hi + 2]) & (window > mask)
        if not peaks.any():
            return invalid_altitude(
                f"no return between {self.limits.min_altitude_m:g} and "
                f"{self.max_altitude_m:.2f} m rises above the sidelobes of the leakage below "
                f"{self.limits.min_altitude_m:g} m"
            )
        k = lo + int(np.argmax(np.where(peaks, window, 0.0)))
        peak = float(p[k])
        y0 = math.log(peak)
        ym = math.log(max(float(power[k - 1]), peak * 1e-12))
        yp = math.log(max(float(power[k + 1]), peak * 1e-12))
        curv = ym - 2.0 * y0 + yp
        delta = 0.0 if curv >= 0.0 else min(0.5, max(-0.5, 0.5 * (ym - yp) / curv))
        bins = self._nearest_surface(power, k, noise, mask)
        alt = (k + delta if bins is None else bins) * self.range_resolution_m - self.range_bias_m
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


    def _nearest_surface(self, power: np.ndarray, k: int, noise: float,
                         mask: np.ndarray) -> float | None:
        """Range (bins) of the floor's nearest surface: centroid less the extent (step 5).

        What is not the return: the noise median or the leak's sidelobe envelope (``mask``
        of the window's bins without its margin), the larger. None near the window's ends
        (the parabolic peak is used there)."""
        a, b = k - SPREAD_BEFORE, k + SPREAD_AFTER
        if a < self.first_bin + SPREAD_BEFORE or b > self.last_bin:
            return None
        leak = mask[a - self.first_bin : b + 1 - self.first_bin] / SIDELOBE_MARGIN
        q = np.clip(power[a : b + 1] - np.maximum(noise, leak), 0.0, None)
        total = float(q.sum())
        if not total > 0.0:
            return None
        c = float((q * _SPREAD_BINS).sum()) / total  # centroid, bins from k
        var = float((q * (_SPREAD_BINS - c) ** 2).sum()) / total
        v_k = float(np.interp(c, *self._kernel_var))
        return k + c - math.sqrt(max(var - v_k, 0.0))


@functools.cache
def hann_kernel_variance(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, variances): variance (bins^2) over the bins ``-SPREAD_BEFORE ..
    SPREAD_AFTER`` of the Hann power response of a point at each offset from the peak bin
    (the kernel term of the extent correction), tabulated every 0.01 bin; computed once per
    sample count (a profile switch rebuilds the search)."""
    w = range_window(samples)
    n = np.arange(samples)
    offsets = np.round(np.arange(-SPREAD_BEFORE, SPREAD_AFTER + 0.005, 0.01), 2)
    d = _SPREAD_BINS[None, :] - offsets[:, None]  # (offsets, bins)
    resp = np.abs(np.exp(-2j * np.pi * d[:, :, None] * n / samples) @ w) ** 2
    resp /= resp.sum(axis=1, keepdims=True)
    mean = (resp * _SPREAD_BINS).sum(axis=1, keepdims=True)
    return offsets, (resp * (_SPREAD_BINS - mean) ** 2).sum(axis=1)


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

    def noise_ln(self, loops: int) -> float:
        """The last :meth:`estimate`'s noise floor over ``loops`` loops, ln power per loop: the
        median its search already took (:func:`onboard_agent.dsp.level.profile_noise_ln`
        defines the same value)."""
        return math.log(max(self.search.noise_power, 1e-30) / loops)
