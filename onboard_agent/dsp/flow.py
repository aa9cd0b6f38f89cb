"""Doppler-angle heatmaps of the downward radar (the paper's Algorithm 1), fast path.

What is computed (docs/dsp.md has the full definition, the plain version is
:mod:`onboard_agent.dsp.reference`): for each sub-array (X, Y) of architecture.md 4.1, keep
fast-time samples 0, K, 2K, ...; remove the mean over the FIFO's loops; doppler DFT over the
loops (centred); Bartlett angle spectrum on -theta_max..theta_max; remove the mean over the
samples; ``P = mean_n |a^H D|^2``; ``H = clip((ln P - lo) / (hi - lo), 0, 1)``; area-resize
to M x N. Output float32 (2, M, N): channel 0 = X, 1 = Y; rows = doppler low -> high;
columns = angle -theta_max -> +theta_max.

How it is made fast (each step is exact, not an approximation):

* the sub-array sums, the subsampling by K and the removal of the mean over samples are
  linear and per loop, so they happen once, when a batch enters the FIFO (one compiled pass
  over the cube that also forms the windowed boresight, :func:`kernels.beams`); the FIFO
  stores only the reduced (2 x 4 x N_s/K) loops;
* the doppler DFT runs over the FIFO in ring order (a per-bin phase ramp, invisible to the
  power), as real-rows matrix products along the two prime factors for lengths with a large
  prime factor (:mod:`onboard_agent.dsp.dft`) or an FFT; the mean over loops is removed by
  zeroing the DC bin afterwards;
* ``mean_n |a^H D_d|^2 = a^H R_d a`` with the 4x4 covariance ``R_d`` of each doppler bin;
  for a uniform 4-element array this needs only the lag sums ``rho_m = sum_k R_d[k, k+m]``
  (m = 0..3, compiled), so the angle spectrum is one real matrix product with a (8 x angles)
  matrix;
* fftshift (and the DFT's output order) is a column permutation of the precomputed
  row-resize weights; the area resize and the map to [0, 1] are one compiled loop over
  the few non-zero weights (:mod:`onboard_agent.dsp.kernels`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from onboard_agent.dsp.altitude import (
    AltitudeEstimate,
    AltitudeEstimator,
    AltitudeLimits,
    invalid_altitude,
)
from onboard_agent.dsp.checks import cube_problem, values_problem
from onboard_agent.dsp.dft import DopplerDft
from onboard_agent.dsp.fifo import ChirpFifo
from onboard_agent.dsp.geometry import (
    DOWN_CHANNELS,
    SUBARRAY_PAIRS,
    SUBARRAY_SIZE,
    angle_grid_deg,
    doppler_axis_hz,
)
from onboard_agent.dsp.kernels import area_heatmap, beams, lag_sums, warm_up
from onboard_agent.dsp.level import DOWN_REFERENCE_COUNTS, LevelReference
from onboard_agent.dsp.resize import area_axis, area_weights, interval_weights
from onboard_agent.radar.cube import RadarFrame
from onboard_agent.radar.profile import Profile

FLOW_STAGES: tuple[str, ...] = ("check", "fifo", "altitude", "doppler", "angle", "heatmap")


@dataclass(frozen=True)
class FlowHeatmap:
    """One downward update: the flow model's input and the altitude.

    ``heatmap`` is float32 (2, M, N) in [0, 1] (channel 0 = X, 1 = Y, rows doppler low ->
    high, columns angle -theta_max -> +theta_max), or ``None`` when the update produced none
    (``valid`` False, ``reason`` says why: bad cube, gappy frame, FIFO still filling).
    """

    heatmap: np.ndarray | None
    altitude: AltitudeEstimate
    valid: bool
    reason: str
    fifo_loops: int  # loops in the FIFO after this update


def lag_power_matrix(angles_deg: np.ndarray, samples: int) -> np.ndarray:
    """(8, angles) real matrix from ``[Re rho_0, Im rho_0, ..., Re rho_3, Im rho_3]`` to P.

    ``P(theta) = (rho_0 + 2 sum_m Re(exp(-j pi m sin theta) rho_m)) / samples``.
    """
    s = np.sin(np.deg2rad(angles_deg))
    t = np.zeros((2 * SUBARRAY_SIZE, s.size))
    t[0] = 1.0
    for m in range(1, SUBARRAY_SIZE):
        t[2 * m] = 2.0 * np.cos(np.pi * m * s)
        t[2 * m + 1] = 2.0 * np.sin(np.pi * m * s)
    return t / samples


def doppler_row_weights(profile: Profile) -> np.ndarray:
    """(M, N_d) weights from the FIFO's centred doppler bins to the heatmap rows.

    Default: the area resize. With ``flow.doppler_span_m_s`` the rows are that velocity span
    cut in M equal intervals and each row is the overlap-weighted mean of the bins
    ``[(d - N_d//2 - 1/2) dv, (d - N_d//2 + 1/2) dv)`` (dv = ``fifo_v_res_m_s``); where the
    FIFO's +-v_max does not reach, a row's weights sum to less than 1 and the rest of the row
    counts as the bottom of the ln-power window (0 in the heatmap).
    """
    n = profile.fifo_loops
    if profile.flow.doppler_span_m_s is None:
        return area_weights(n, profile.flow.heatmap_rows)
    dv = profile.fifo_v_res_m_s
    in_edges = (np.arange(n + 1) - n // 2 - 0.5) * dv
    return interval_weights(in_edges, profile.doppler_row_edges_m_s())


class FlowProcessor:
    """Chirp FIFO + altitude + doppler-angle heatmaps for one profile; buffers reused.

    Call :meth:`update` with every arriving batch of loops (normally one frame; at most the
    FIFO's size). It never raises on bad input: the result carries ``valid`` and a
    ``reason``. ``stage_ns`` holds the duration of each stage of the last update
    (:data:`FLOW_STAGES`, nanoseconds).
    """

    def __init__(self, profile: Profile, limits: AltitudeLimits | None = None) -> None:
        flow, down = profile.flow, profile.down
        self.profile = profile
        self.size = profile.fifo_loops
        self.k = flow.range_subsample
        self.nsub = profile.subsampled_samples
        self.samples = down.samples
        self.angles_deg = angle_grid_deg(flow.theta_max_deg, flow.theta_res_deg)
        self.doppler_hz = doppler_axis_hz(self.size, down.loop_time_us * 1e-6)
        cols = flow.heatmap_cols
        edges = profile.doppler_row_edges_m_s()
        self.row_doppler_hz = (edges[:-1] + edges[1:]) / down.wavelength_m  # v = f lambda / 2
        self.col_angles_deg = area_axis(self.angles_deg, cols)
        self.lo, self.hi = flow.log_power_range
        n, ns4 = self.size, SUBARRAY_SIZE * self.nsub
        self.dft = DopplerDft(n, (2, ns4))
        self.fifo = ChirpFifo(n, (2, ns4), np.complex64, order=self.dft.order)
        # sub-array elements 0..3 = X, 4..7 = Y, each the sum of two channels
        pairs = np.array([pair for axis in SUBARRAY_PAIRS for pair in axis], dtype=np.int64)
        self._pair_a, self._pair_b = pairs[:, 0].copy(), pairs[:, 1].copy()
        self._bore = np.empty((n, self.samples), dtype=np.complex64)
        self._stage = np.empty((n, 2 * SUBARRAY_SIZE, self.nsub), dtype=np.complex64)
        self._lag_power = lag_power_matrix(self.angles_deg, self.nsub).astype(np.float32)
        na = self.angles_deg.size
        # rows: (doppler bin, X/Y) of the spectrum, then one constant row at the window's
        # bottom that takes the weight of rows the FIFO's doppler axis does not cover
        self._power = np.empty((n * 2 + 2, na), dtype=np.float32)
        self._spectrum_rows = self.dft.spectrum.view(np.float32).reshape(n * 2, -1)
        self._lags = np.empty((n * 2, 2 * SUBARRAY_SIZE), dtype=np.float32)
        w_rows = doppler_row_weights(profile)
        centred = np.argsort(np.fft.fftshift(np.arange(n)))  # centred row of each frequency
        w_rows = w_rows[:, centred[self.dft.bins]]  # (M, spectrum rows), CSR below
        floor = np.clip(1.0 - w_rows.sum(axis=1), 0.0, 1.0)
        w_rows = np.hstack([w_rows, np.where(floor > 1e-12, floor, 0.0)[:, None]])
        nonzero = w_rows > 0
        self._row_ptr = np.concatenate([[0], np.cumsum(nonzero.sum(axis=1))]).astype(np.int64)
        self._row_index = np.nonzero(nonzero)[1].astype(np.int64)
        self._row_weight = w_rows[nonzero].astype(np.float32)
        self._resize_row = np.empty(2 * na, dtype=np.float32)  # area_heatmap's scratch
        self._cols_t = np.ascontiguousarray(area_weights(self.angles_deg.size, cols).T, np.float32)
        self._scale = 1.0 / (self.hi - self.lo)
        self._dc_row = int(np.flatnonzero(self.dft.bins == 0)[0])
        self.altimeter = AltitudeEstimator(down, limits or AltitudeLimits())
        warm_up()  # compile the kernels now, not on the first frame in flight
        self.stage_ns = np.zeros(len(FLOW_STAGES), dtype=np.int64)
        self.follow_noise = flow.level == "noise"
        self.level_shift_ln = 0.0  # the last heatmap's window shift (dsp/level.py), ln power
        self.level = LevelReference.measure(
            self._boresight_noise_ln, (min(down.loops_per_frame, n), DOWN_CHANNELS, self.samples),
            DOWN_REFERENCE_COUNTS, down.adc_bits)

    def reset(self) -> None:
        """Empty the FIFO (e.g. after a profile switch or a long gap)."""
        self.fifo.reset()

    def update_frame(self, frame: RadarFrame) -> FlowHeatmap:
        """:meth:`update` on an assembled frame; frames with zero-filled bytes are gappy."""
        return self.update(frame.cube, gappy=frame.has_gaps or not frame.complete)

    def _boresight_noise_ln(self, cube: np.ndarray) -> float:
        """Noise floor (dsp/level.py) of a valid cube; the FIFO is not touched."""
        loops = cube.shape[0]
        bore = self._bore[:loops]
        beams(np.ascontiguousarray(cube).view(np.float32), self._pair_a, self._pair_b, self.k,
              self.altimeter.window, bore.view(np.float32), self._stage[:loops].view(np.float32))
        self.altimeter.estimate(bore)
        return self.altimeter.noise_ln(loops)

    def update(self, cube: np.ndarray, gappy: bool = False) -> FlowHeatmap:
        """Insert a batch of loops (complex64 (loops, 12, samples)) and compute the outputs."""
        clock = time.perf_counter_ns
        t0 = clock()
        reason = cube_problem(cube, "down", DOWN_CHANNELS, self.samples, (1, self.size), gappy)
        if not reason:
            loops = cube.shape[0]
            bore = self._bore[:loops]  # (loops, samples) windowed boresight beam
            total = beams(
                np.ascontiguousarray(cube).view(np.float32), self._pair_a, self._pair_b,
                self.k, self.altimeter.window, bore.view(np.float32),
                self._stage[:loops].view(np.float32),
            )
            reason = values_problem("down", total, total != 0 or bool(bore.any()))
        t1 = clock()
        if reason:
            self.stage_ns[:] = 0
            self.stage_ns[0] = t1 - t0
            return FlowHeatmap(None, invalid_altitude(reason), False, reason, self.fifo.filled)
        self.fifo.push(self._stage[:loops].reshape(loops, 2, -1))
        t2 = clock()
        altitude = self.altimeter.estimate(bore)
        if self.follow_noise:
            self.level_shift_ln = self.level.shift(self.altimeter.noise_ln(loops))
        t3 = clock()
        self.stage_ns[:3] = (t1 - t0, t2 - t1, t3 - t2)
        if not self.fifo.full:
            self.stage_ns[3:] = 0
            why = f"FIFO filling: {self.fifo.filled} of {self.size} loops"
            return FlowHeatmap(None, altitude, False, why, self.fifo.filled)
        self._doppler()
        t4 = clock()
        self._angle()
        t5 = clock()
        heatmap = self._heatmap()
        t6 = clock()
        self.stage_ns[3:] = (t4 - t3, t5 - t4, t6 - t5)
        return FlowHeatmap(heatmap, altitude, True, "", self.fifo.filled)

    def _doppler(self) -> None:
        spectrum = self.dft(self.fifo.data)  # always self.dft.spectrum
        spectrum[self._dc_row] = 0.0  # = removing the mean over loops

    def _angle(self) -> None:
        lag_sums(self._spectrum_rows, self.nsub, self._lags)
        np.matmul(self._lags, self._lag_power, out=self._power[: 2 * self.size])

    def _heatmap(self) -> np.ndarray:
        """ln P clipped to the window, area-resized; the affine map to [0, 1] commutes with
        the resize (its rows sum to 1), so it runs on the small output."""
        lo = float(self.lo + self.level_shift_ln)
        clip_lo = np.float32(math.exp(lo))
        p = self._power
        p[2 * self.size :] = clip_lo
        np.clip(p, clip_lo, np.float32(math.exp(self.hi + self.level_shift_ln)), out=p)
        np.log(p, out=p)
        out = np.empty(self.profile.heatmap_shape, dtype=np.float32)
        area_heatmap(
            p.reshape(self.size + 1, -1), self._row_ptr, self._row_index, self._row_weight,
            self._cols_t, lo, self._scale, self._resize_row, out,
        )
        return out
