"""Plain reference implementations, written for clarity, kept beside the fast ones.

Each function follows the definition in docs/dsp.md step by step on a time-ordered FIFO,
without any of the fast path's rearrangements; tests assert the fast path agrees. The
benchmark reports the fast path's speed relative to these.
"""

from __future__ import annotations

import numpy as np

from onboard_agent.dsp.altitude import (
    AltitudeEstimate,
    AltitudeLimits,
    AltitudeSearch,
    invalid_altitude,
    range_window,
)
from onboard_agent.dsp.capon import RangeAngleHeatmap, range_bins, range_dft
from onboard_agent.dsp.checks import cube_problem, values_problem
from onboard_agent.dsp.flow import FlowHeatmap, doppler_row_weights
from onboard_agent.dsp.geometry import (
    DOWN_CHANNELS,
    FRONT_CHANNELS,
    SUBARRAY_PAIRS,
    SUBARRAY_SIZE,
    angle_grid_deg,
    front_positions,
    sector_columns,
    steering,
)
from onboard_agent.dsp.level import (
    DOWN_REFERENCE_COUNTS,
    FRONT_REFERENCE_COUNTS,
    LevelReference,
    map_noise_ln,
    profile_noise_ln,
)
from onboard_agent.radar.profile import Profile


def area_resize(image: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Area interpolation by exact supersampling: repeat every pixel, then block-average.

    Along an axis of n_in pixels resized to n_out, each input pixel becomes n_out
    sub-pixels and each output pixel is the mean of n_in consecutive sub-pixels.
    """
    n_r, n_c = image.shape
    fine = np.repeat(image, rows, axis=0).reshape(rows, n_r, n_c).mean(axis=1)
    return np.repeat(fine, cols, axis=1).reshape(rows, cols, n_c).mean(axis=2)


def doppler_angle_map(loops: np.ndarray, profile: Profile, shift_ln: float = 0.0
                      ) -> np.ndarray:
    """Normalised, resized doppler-angle heatmaps (2, M, N) of a time-ordered FIFO.

    ``loops`` is complex (fifo_loops, 12, samples), oldest loop first; the ln-power window
    is ``flow.log_power_range + shift_ln`` (dsp/level.py).
    """
    flow = profile.flow
    angles = angle_grid_deg(flow.theta_max_deg, flow.theta_res_deg)
    a = steering(np.arange(SUBARRAY_SIZE), angles).astype(loops.dtype)  # (angles, 4)
    lo, hi = (v + shift_ln for v in flow.log_power_range)
    maps = []
    for pairs in SUBARRAY_PAIRS:
        s = np.stack([loops[:, i] + loops[:, j] for i, j in pairs], axis=1)  # (loops, 4, ns)
        s = s[:, :, :: flow.range_subsample]
        s = s - s.mean(axis=0)
        d = np.fft.fftshift(np.fft.fft(s, axis=0), axes=0)  # (doppler, 4, ns/K)
        y = np.einsum("tk,dkn->dtn", a.conj(), d)  # Bartlett beams (doppler, angle, ns/K)
        y = y - y.mean(axis=2, keepdims=True)
        power = np.mean(np.abs(y) ** 2, axis=2)
        h = np.clip((np.log(np.maximum(power, np.finfo(np.float32).tiny)) - lo) / (hi - lo), 0, 1)
        if flow.doppler_span_m_s is not None:  # physical rows: velocity-interval weights
            h = doppler_row_weights(profile) @ h
        maps.append(area_resize(h, flow.heatmap_rows, flow.heatmap_cols))
    return np.stack(maps).astype(np.float32)


def altitude_power_profile(cube: np.ndarray, bins: int) -> np.ndarray:
    """Range power profile of the boresight beam (first ``bins`` bins)."""
    beam = cube.sum(axis=1)
    spectrum = np.fft.fft(beam * range_window(cube.shape[2]), axis=1)
    return (np.abs(spectrum) ** 2).sum(axis=0)[:bins]


class ReferenceFlow:
    """Plain downward pipeline: a list-based time-ordered FIFO, altitude, heatmaps."""

    def __init__(self, profile: Profile, limits: AltitudeLimits | None = None) -> None:
        self.profile = profile
        self.size = profile.fifo_loops
        self.search = AltitudeSearch(profile.down, limits or AltitudeLimits())
        self.history = np.zeros((0, DOWN_CHANNELS, profile.down.samples), dtype=np.complex64)
        down = profile.down
        shape = (min(down.loops_per_frame, self.size), DOWN_CHANNELS, down.samples)
        self.level = LevelReference.measure(self._noise_ln, shape, DOWN_REFERENCE_COUNTS,
                                            down.adc_bits)

    def _noise_ln(self, cube: np.ndarray) -> float:
        power = altitude_power_profile(cube, self.search.bins_needed)
        return profile_noise_ln(power, self.search.first_bin, self.search.last_bin,
                                cube.shape[0])

    def update(self, cube: np.ndarray, gappy: bool = False) -> FlowHeatmap:
        samples = self.profile.down.samples
        reason = cube_problem(cube, "down", DOWN_CHANNELS, samples, (1, self.size), gappy)
        if not reason:
            reason = values_problem("down", complex(cube.sum()), bool(np.any(cube)))
        if reason:
            return FlowHeatmap(None, invalid_altitude(reason), False, reason, len(self.history))
        self.history = np.concatenate([self.history, cube])[-self.size :]
        altitude: AltitudeEstimate = self.search.estimate(
            altitude_power_profile(cube, self.search.bins_needed)
        )
        shift = 0.0
        if self.profile.flow.level == "noise":
            shift = self.level.shift(self._noise_ln(cube))
        if len(self.history) < self.size:
            why = f"FIFO filling: {len(self.history)} of {self.size} loops"
            return FlowHeatmap(None, altitude, False, why, len(self.history))
        heatmap = doppler_angle_map(self.history, self.profile, shift)
        return FlowHeatmap(heatmap, altitude, True, "", len(self.history))


def covariance(snapshots: np.ndarray) -> np.ndarray:
    """Sample covariance ``X X^H / K`` of snapshots (elements, K)."""
    return snapshots @ snapshots.conj().T / snapshots.shape[1]


def bartlett_power(r: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Bartlett (delay-and-sum) power ``a^H R a`` for each steering row of ``a``."""
    return np.einsum("tk,kl,tl->t", a.conj(), r, a).real


def capon_power(r: np.ndarray, a: np.ndarray, loading: float) -> np.ndarray:
    """Capon (MVDR) power ``1 / (a^H (R + kappa tr(R)/M I)^-1 a)`` per steering row."""
    m = r.shape[0]
    loaded = r + loading * np.trace(r).real / m * np.eye(m)
    return 1.0 / np.einsum("tk,kl,tl->t", a.conj(), np.linalg.inv(loaded), a).real


def reference_range_angle(cube: np.ndarray, profile: Profile, gappy: bool = False
                          ) -> RangeAngleHeatmap:
    """Plain Capon range-angle map and sector crops of one forward frame."""
    front, obstacle = profile.front, profile.obstacle
    ranges = range_bins(profile)
    angles = angle_grid_deg(obstacle.angle_max_deg, obstacle.angle_res_deg)
    loops = (front.loops_per_frame, front.loops_per_frame)
    reason = cube_problem(cube, "front", FRONT_CHANNELS, front.samples, loops, gappy)
    if not reason:
        reason = values_problem("front", complex(cube.sum()), bool(np.any(cube)))
    if reason:
        return RangeAngleHeatmap(None, (), ranges, angles, False, reason)
    power = capon_log_map(cube, profile)
    if obstacle.level == "noise":
        level = LevelReference.measure(
            lambda c: map_noise_ln(capon_log_map(c, profile)),
            (front.loops_per_frame, FRONT_CHANNELS, front.samples), FRONT_REFERENCE_COUNTS,
            front.adc_bits)
        power -= level.shift(map_noise_ln(power))
    crops = tuple(power[:, cols] for cols in sector_columns(angles))
    return RangeAngleHeatmap(power, crops, ranges, angles, True, "")


def capon_log_map(cube: np.ndarray, profile: Profile) -> np.ndarray:
    """ln Capon power (ranges, angles) of a forward cube plus ``obstacle.log_power_offset``,
    before any level shift."""
    front, obstacle = profile.front, profile.obstacle
    ranges = range_bins(profile)
    angles = angle_grid_deg(obstacle.angle_max_deg, obstacle.angle_res_deg)
    a = steering(front_positions(front), angles).astype(cube.dtype)
    if obstacle.range_rows is None:
        spectrum = np.fft.fft(cube * range_window(front.samples), axis=2)  # (loops, 8, bins)
    else:  # a served cfg: the serving grid's window and range frequencies
        spectrum = np.einsum("rn,lcn->lcr", range_dft(profile), cube)
    rows = []
    for r in range(ranges.size):
        rows.append(np.log(capon_power(covariance(spectrum[:, :, r].T), a,
                                       obstacle.diagonal_loading)))
    return (np.asarray(rows) + obstacle.log_power_offset).astype(np.float32)
