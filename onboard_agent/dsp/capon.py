"""Capon (MVDR) range-angle heatmaps of the forward radar and the three sector crops.

Definition (plain version in :mod:`onboard_agent.dsp.reference`): Hann-windowed range DFT of
each chirp; for each range bin up to ``obstacle.max_range_m`` the 8x8 covariance over the
frame's loops ``R = X X^H / L``, diagonal loading ``R + kappa tr(R) / 8 I``, and
``P(theta) = 1 / (a^H R^-1 a)`` on -angle_max..angle_max. The map is ``ln P`` (float32, rows
= range near -> far, columns = angle left -> right); crops are its columns in the sectors of
architecture.md 4.2 (left [-45, -15), center [-15, 15], right (15, 45] deg). The eight channels
of one loop form one snapshot (full aperture; the small TDM motion phase between the two TX
groups is not compensated, see docs/dsp.md).

Fast path: the windowed range DFT of the kept bins is one matrix product, the covariances one
batched product, and the quadratic forms ``a^H R^-1 a`` for all angles one real matrix
product of the flattened inverses with a precomputed (128 x angles) matrix.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from onboard_agent.dsp.altitude import range_window
from onboard_agent.dsp.checks import cube_problem, values_problem
from onboard_agent.dsp.geometry import (
    FRONT_CHANNELS,
    angle_grid_deg,
    front_positions,
    sector_columns,
    steering,
)
from onboard_agent.dsp.level import FRONT_REFERENCE_COUNTS, LevelReference, map_noise_ln
from onboard_agent.radar.chirp import C
from onboard_agent.radar.cube import RadarFrame
from onboard_agent.radar.fromcfg import window_samples
from onboard_agent.radar.profile import Profile

CAPON_STAGES: tuple[str, ...] = ("check", "range", "covariance", "inverse", "spectrum", "crops")
CROP_LOG_RANGE: tuple[float, float] = (3.0, 15.0)
"""Fixed ln-power window of the crops mapped to [0, 1] for the collision model (noise floor
of the simulated front radar .. a strong wall); the window the simulated datasets use."""
RETURN_FLOOR_LN = 9.6
"""ln power a cell needs to count as a surface return (0.55 of :data:`CROP_LOG_RANGE`): 90 % of
the simulated empty crops' strongest cells within 1.2 m are below it."""
RETURN_DROP_LN = math.log(4.0)
"""A return is kept down to 6 dB below the strongest one of its sector."""
RETURNS_MARGIN_M = 0.2
"""Returns are used this far beyond the obstacle label range (``obstacle.obstacle_range_m``)."""


@dataclass(frozen=True)
class RangeAngleHeatmap:
    """One forward update: the Capon map (ln power) and its left / center / right crops.

    ``power`` is float32 (ranges, angles) or ``None`` when ``valid`` is False (``reason``
    says why). ``crops`` are views of ``power``: (ranges, columns of the sector) each.
    """

    power: np.ndarray | None
    crops: tuple[np.ndarray, ...]
    ranges_m: np.ndarray
    angles_deg: np.ndarray
    valid: bool
    reason: str


def range_bins(profile: Profile) -> np.ndarray:
    """Ranges (m) of the map's rows (:meth:`Profile.front_rows_m`)."""
    return profile.front_rows_m()


def range_dft(profile: Profile) -> np.ndarray:
    """(rows, samples) complex128: the Hann-windowed range DFT evaluated at the map's rows.

    Own bins: ``w[n] exp(-2 pi j k n / N_s)``. With ``obstacle.range_rows`` (a served cfg) the
    window spans the first ``N_w = c f_s / (2 S step)`` samples -- the sweep whose bandwidth
    gives the serving grid's range resolution ``step`` -- and each row is evaluated at the beat
    frequency of its range, ``2 S (r + bias) / c`` (the cfg's bias: measured = true + bias),
    so a surface looks as it does through the serving profile's own chirp."""
    front = profile.front
    ns = front.samples
    n = np.arange(ns)
    if profile.obstacle.range_rows is None:
        k = np.arange(range_bins(profile).size)
        return np.exp(-2j * np.pi * np.outer(k, n) / ns) * range_window(ns)
    step = profile.obstacle.range_rows[1]
    n_win = window_samples(front, step)
    slope_hz_s, fs = front.slope_mhz_us * 1e12, front.sample_rate_ksps * 1e3
    cycles = 2.0 * slope_hz_s * (range_bins(profile) + front.range_bias_m) / C / fs
    out = np.zeros((cycles.size, ns), dtype=np.complex128)
    out[:, :n_win] = np.exp(-2j * np.pi * np.outer(cycles, n[:n_win])) * range_window(n_win)
    return out


def collision_input_shape(profile: Profile) -> tuple[int, int, int]:
    """(1, R, A) of one sector crop: the kept forward range bins x the widest sector's angle
    columns (the dataset pads the narrower sectors to this width)."""
    ob = profile.obstacle
    cols = sector_columns(angle_grid_deg(ob.angle_max_deg, ob.angle_res_deg))
    return (1, int(range_bins(profile).size), max(c.stop - c.start for c in cols))


def quadratic_form_matrix(a: np.ndarray) -> np.ndarray:
    """(2 M^2, angles) real matrix: flattened float view of Hermitian ``Q`` -> ``a^H Q a``."""
    b = np.einsum("ti,tj->ijt", a.conj(), a).reshape(-1, a.shape[0])  # conj(a_i) a_j
    out = np.empty((2 * b.shape[0], b.shape[1]))
    out[0::2] = b.real
    out[1::2] = -b.imag
    return out


class CaponProcessor:
    """Forward radar: Capon range-angle map and sector crops per frame; buffers reused.

    :meth:`update` never raises on bad input; ``stage_ns`` holds the last update's stage
    durations (:data:`CAPON_STAGES`, nanoseconds).
    """

    def __init__(self, profile: Profile) -> None:
        front, obstacle = profile.front, profile.obstacle
        self.profile = profile
        self.loops = front.loops_per_frame
        self.samples = front.samples
        self.ranges_m = range_bins(profile)
        self.angles_deg = angle_grid_deg(obstacle.angle_max_deg, obstacle.angle_res_deg)
        self.sectors = sector_columns(self.angles_deg)
        self.loading = obstacle.diagonal_loading / FRONT_CHANNELS
        self.offset = obstacle.log_power_offset
        nr, m = self.ranges_m.size, FRONT_CHANNELS
        self._dft = range_dft(profile).astype(np.complex64)  # (rows, samples)
        self._spec = np.empty((nr, self.loops * m), dtype=np.complex64)
        self._spec_conj = np.empty((nr, self.loops, m), dtype=np.complex64)
        self._cov = np.empty((nr, m, m), dtype=np.complex64)
        a = steering(front_positions(front), self.angles_deg)
        self._quad = quadratic_form_matrix(a).astype(np.float32)
        self.stage_ns = np.zeros(len(CAPON_STAGES), dtype=np.int64)
        self.follow_noise = False  # while the reference is measured
        self.level_shift_ln = 0.0  # the last map's shift (dsp/level.py), ln power
        self.level = LevelReference.measure(self._map_noise_ln,
                                            (self.loops, FRONT_CHANNELS, self.samples),
                                            FRONT_REFERENCE_COUNTS, front.adc_bits)
        self.follow_noise = obstacle.level == "noise"
        self.stage_ns[:] = 0

    def _map_noise_ln(self, cube: np.ndarray) -> float:
        """Noise floor (dsp/level.py) of the map of a valid cube, without a level shift."""
        res = self.update(cube)
        if res.power is None:
            raise ValueError(f"front level reference: {res.reason}")
        return map_noise_ln(res.power)

    @staticmethod
    def normalise(crop: np.ndarray) -> np.ndarray:
        """ln-power crop -> float32 in [0, 1] through the fixed :data:`CROP_LOG_RANGE`."""
        lo, hi = CROP_LOG_RANGE
        return np.clip((crop - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)

    def model_input(self, result: RangeAngleHeatmap) -> np.ndarray:
        """The collision model's batch: float32 (3, ranges, W) in [0, 1], left / center /
        right, each crop normalised and edge-padded on its outer side (left crop at its left,
        right crop at its right) to the widest sector W (31 columns at 1 deg)."""
        width = max(s.stop - s.start for s in self.sectors)
        out = np.empty((len(result.crops), self.ranges_m.size, width), dtype=np.float32)
        for i, crop in enumerate(result.crops):
            missing = width - crop.shape[1]
            before = missing if i == 0 else 0
            out[i, :, before : before + crop.shape[1]] = self.normalise(crop)
            out[i, :, :before] = out[i, :, before : before + 1]
            after = before + crop.shape[1]
            out[i, :, after:] = out[i, :, after - 1 : after]
        return out

    def returns(self, result: RangeAngleHeatmap, near_m: float,
                far_m: float) -> tuple[np.ndarray, ...]:
        """Where the surfaces are, per sector: (K, 2) float64 (forward, right) m in the radar
        frame (forward along boresight, right = +angle; the radar sits at the vehicle's
        centre). Per angle column, the nearest range in [``near_m``, ``far_m``] whose power is
        >= :data:`RETURN_FLOOR_LN` and within :data:`RETURN_DROP_LN` of the sector's strongest
        cell there; columns without one give no point. Empty for an invalid map."""
        rows = np.flatnonzero((self.ranges_m >= near_m) & (self.ranges_m <= far_m))
        if result.power is None or rows.size == 0:
            return tuple(np.empty((0, 2)) for _ in self.sectors)
        band = result.power[rows]
        out = []
        for cols in self.sectors:
            sub = band[:, cols]
            peak = float(sub.max(initial=-np.inf))
            strong = sub >= max(RETURN_FLOOR_LN, peak - RETURN_DROP_LN)
            hit = strong.any(axis=0)
            r = self.ranges_m[rows[strong.argmax(axis=0)[hit]]]
            theta = np.radians(self.angles_deg[cols][hit])
            out.append(np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1))
        return tuple(out)

    def update_frame(self, frame: RadarFrame) -> RangeAngleHeatmap:
        """:meth:`update` on an assembled frame; frames with zero-filled bytes are gappy."""
        return self.update(frame.cube, gappy=frame.has_gaps or not frame.complete)

    def update(self, cube: np.ndarray, gappy: bool = False) -> RangeAngleHeatmap:
        """Capon map of one frame: complex64 (loops, 8, samples)."""
        clock = time.perf_counter_ns
        t0 = clock()
        loops = (self.loops, self.loops)
        reason = cube_problem(cube, "front", FRONT_CHANNELS, self.samples, loops, gappy)
        if not reason:
            reason = values_problem("front", complex(cube.sum()), bool(cube.any()))
        t1 = clock()
        if reason:
            self.stage_ns[:] = 0
            self.stage_ns[0] = t1 - t0
            return RangeAngleHeatmap(None, (), self.ranges_m, self.angles_deg, False, reason)
        nr, m = self.ranges_m.size, FRONT_CHANNELS
        np.matmul(self._dft, cube.reshape(-1, self.samples).T, out=self._spec)
        t2 = clock()
        snaps = self._spec.reshape(nr, self.loops, m)
        np.conjugate(snaps, out=self._spec_conj)
        np.matmul(snaps.transpose(0, 2, 1), self._spec_conj, out=self._cov)
        diag = self._cov.reshape(nr, m * m)[:, :: m + 1]
        diag += (self.loading * diag.real.sum(axis=1))[:, None]
        t3 = clock()
        try:
            inverse = np.linalg.inv(self._cov)
        except np.linalg.LinAlgError:
            why = "front covariance is singular (set obstacle.diagonal_loading > 0); skipped"
            return RangeAngleHeatmap(None, (), self.ranges_m, self.angles_deg, False, why)
        t4 = clock()
        power = inverse.view(np.float32).reshape(nr, -1) @ self._quad  # a^H R^-1 a
        np.log(power, out=power)
        np.negative(power, out=power)
        power -= math.log(self.loops) - self.offset  # R = X X^H / L; a served cfg's level
        if not np.isfinite(power).all():
            why = "front Capon spectrum is not finite (ill-conditioned covariance); skipped"
            return RangeAngleHeatmap(None, (), self.ranges_m, self.angles_deg, False, why)
        if self.follow_noise:
            self.level_shift_ln = self.level.shift(map_noise_ln(power))
            power -= np.float32(self.level_shift_ln)
        t5 = clock()
        crops = tuple(power[:, cols] for cols in self.sectors)
        t6 = clock()
        self.stage_ns[:] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
        return RangeAngleHeatmap(power, crops, self.ranges_m, self.angles_deg, True, "")
