"""Instantaneous Doppler ego-motion of the downward radar: the classical physics estimator.

From ONE frame's cube (loops x 12 virtual channels x samples, calibrated, architecture.md 4.1)
the radar's velocity over a static floor, by least squares over the whole virtual array
(the formulation of Kellner et al., ITSC 2013): every strong range-doppler cell of the floor
gives one radial velocity ``v_r`` (m/s, receding positive) and one direction of arrival
``u = (u_x, u_y, u_z)`` (unit vector in the array frame, ``u_z`` toward the boresight);
a static point seen from a radar moving at ``v`` has ``v_r = -v . u``, which is fitted for
``(v_x, v_y, v_z)`` with outlier rejection. docs/dsp.md ("Doppler ego-motion") has the
definition, the measurements and the limits.

Steps per frame (compiled loops, one FFT and one BLAS product):

1. range DFT of every chirp with a Hann window over the samples (scipy FFT), keeping the
   bins of the search window ``[min_range_m, max_range_m]``;
2. doppler DFT over the frame's loops, no window: one real matrix product with the
   ``n`` distinct cosine / sine rows of the DFT (:class:`~onboard_agent.dsp.dft.RealRows`,
   half the multiplications of a complex product; 37 loops is prime, where an FFT is slow)
   and one compiled pass that forms the complex spectrum; the Hann-windowed
   spectrum and the spectrum of the Hann window's time derivative are then exact
   three-bin combinations of it (``H_k = X_k / 2 - (X_{k-1} + X_{k+1}) / 4``,
   ``H'_k = (pi / N) (X_{k-1} - X_{k+1}) / 2j``);
3. cell power ``P = sum_c |H_c|^2`` over the 12 channels; a cell is a candidate when
   ``P`` exceeds the median cell power of the window by ``snr_db``; the ``max_cells``
   strongest are kept;
4. each cell's doppler frequency by reassignment,
   ``f = f_k - Im(sum_c H'_c conj(H_c)) / (2 pi P)`` (cycles per loop): the power-weighted
   mean frequency of what the cell holds, not the bin centre (a bin of one 37-loop frame is
   0.1 m/s wide: the bin centre over-read 0.15 m/s by 40-200 % in simulation);
   ``v_r = f lambda / (2 T_loop)``, within +-v_max (``|v_r| < lambda / (4 T_loop)``);
5. TDM-MIMO: the chirp of slot ``s`` starts ``s T_c`` after slot 0's, so channel ``c`` of
   slot ``s`` carries the extra doppler phase ``2 pi f s T_c / T_loop``, removed per cell
   before the angle;
6. direction of arrival from all 12 channels: the phase of the summed lag-1 products of the
   channel pairs one column apart (8 pairs) and one row apart (8 pairs),
   ``u_x = -arg(sum z_{col+1} conj(z_col)) / (pi d)``, likewise ``u_y``, with ``d`` the
   element pitch in half wavelengths at the carrier (steering ``exp(-j pi d (col u_x +
   row u_y))``, docs/dsp.md); ``u_z = sqrt(1 - u_x^2 - u_y^2)`` (downward radar, the floor
   is in front of the array); a cell with ``u_x^2 + u_y^2 >= 1`` is dropped;
6b. refinement (``refine_iterations`` > 0, default 4): Newton ascent from that direction to
   the peak of the cell's Bartlett power ``|sum_c z_c exp(j pi d (col u_x + row u_y))|^2``,
   and the frequency re-measured by reassignment in the beam toward the peak. A cell of a
   diffuse floor holds two patches (the range ring meets the iso-doppler line twice); with
   unequal power the per-axis phases of step 6 put the direction off the iso-doppler line,
   the peak sits on the stronger patch, and the beam's frequency is that patch's;
7. robust fit of ``-v_r = v_x u_x + v_y u_y + v_z u_z``: least squares, then iteratively
   reweighted least squares with Huber then Tukey (biweight) weights on the residual scale
   ``1.4826 MAD``; inliers = cells with a non-zero final weight.

The estimate is ``valid`` only with at least ``min_inliers`` inliers, a non-degenerate
geometry (the smallest eigenvalue ``lambda_min`` of the inliers' ``A^T A / n`` above
``min_spread``), at least ``min_oblique`` inliers off nadir (``|u_xy| >= oblique``: cells
at nadir have ``v_r ~ 0`` whatever the horizontal velocity), a residual spread below
``max_residual_m_s``, a standard error of ``v_x, v_y`` (from ``(A^T W A)^-1`` and the
residual of the oblique inliers, floored at ``min_scale_m_s``) below ``max_sigma_m_s`` and
a speed inside the doppler ambiguity (``|v| < v_max``). Otherwise ``vx, vy, vz`` are NaN:
never a confident wrong value.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.fft

from onboard_agent.dsp.checks import cube_problem, values_problem
from onboard_agent.dsp.dft import RealRows
from onboard_agent.dsp.ego_kernels import (
    cell_power,
    ego_cells,
    lag_pairs,
    real_rows_spectrum,
    robust_fit,
    warm_up,
)
from onboard_agent.dsp.geometry import DOWN_CHANNELS
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import RadarFrame

EGO_STAGES: tuple[str, ...] = ("check", "range", "doppler", "fit")


@dataclass(frozen=True)
class EgoMotionConfig:
    """Parameters of :class:`EgoMotionEstimator` (units in the names).

    ``pitch_half_wavelengths``: element pitch of the virtual array in half wavelengths at the
    carrier (the board file's grid is nominally lambda / 2: 1.0; the simulator's ODS antenna
    is designed at 62 GHz, so at the 40hz profile's 61.57 GHz carrier its pitch is 0.993 and
    1.0 over-reads speed by 0.7 %). ``refine_iterations``: Newton steps from each cell's
lag-phase direction to the peak of its 12-channel Bartlett power, the cell's frequency then
re-measured in the beam toward that peak (step 6b of the module doc; 0 = off: then off the
array axes the estimate is pulled toward the nearest axis, 2-5 cm/s at 0.3-0.5 m/s 30 deg
off +X, docs/dsp.md). ``min_scale_m_s`` is added to the robust residual scale
of the weights and floors the residual of the standard error.
    """

    max_cells: int = 64
    snr_db: float = 10.0
    min_range_m: float = 0.2
    max_range_m: float | None = None  # None: the radar's usable range
    min_inliers: int = 10
    full_inliers: int = 40
    min_spread: float = 1e-4
    max_sigma_m_s: float = 0.05
    max_residual_m_s: float = 0.15
    min_scale_m_s: float = 0.01
    oblique: float = 0.15
    min_oblique: int = 8
    iterations: int = 12
    pitch_half_wavelengths: float = 1.0
    floor_margin_bins: int = 2
    ghost_margin_bins: int = 2
    refine_iterations: int = 4

    def __post_init__(self) -> None:
        if self.max_cells < 3 or self.min_inliers < 3 or self.iterations < 0:
            raise ValueError(f"EgoMotionConfig: max_cells {self.max_cells} and min_inliers "
                             f"{self.min_inliers} must be >= 3, iterations >= 0")


@dataclass(frozen=True)
class EgoMotionEstimate:
    """One frame's ego-motion. Velocities m/s in the array frame of architecture.md 4.1 (``vz``
    along the boresight, toward the floor positive); NaN when not ``valid``.

    ``residual_m_s``: weighted rms residual of the oblique inliers (m/s); ``sigma_m_s``: the
    larger standard error of ``vx, vy``, ``max(residual, min_scale) sqrt(diag (A^T W A)^-1)``
    (m/s); ``inliers`` / ``cells``: cells kept by the robust fit / cells
    fitted; ``confidence`` 0..1 (0 when not valid):
    ``min(1, inliers / full_inliers) * (1 - sigma / max_sigma)``. ``cell_u`` (n, 3)
    and ``cell_vr_m_s`` (n,): each fitted cell's direction and radial velocity,
    ``cell_inlier`` (n,) bool, ``cell_range_m`` (n,) the range bin's range (m); ``reason``
    says why an estimate is not valid.
    """

    vx: float
    vy: float
    vz: float
    residual_m_s: float
    sigma_m_s: float
    inliers: int
    cells: int
    confidence: float
    valid: bool
    reason: str
    cell_u: np.ndarray
    cell_vr_m_s: np.ndarray
    cell_inlier: np.ndarray
    cell_range_m: np.ndarray

    @property
    def velocity(self) -> tuple[float, float]:
        return (self.vx, self.vy)


def _invalid(reason: str, cells: int = 0, inliers: int = 0, residual: float = math.nan,
             u: np.ndarray | None = None, vr: np.ndarray | None = None,
             inlier: np.ndarray | None = None, ranges: np.ndarray | None = None
             ) -> EgoMotionEstimate:
    z3, z1 = np.zeros((0, 3)), np.zeros(0)
    return EgoMotionEstimate(
        math.nan, math.nan, math.nan, residual, math.nan, inliers, cells, 0.0, False, reason,
        z3 if u is None else u, z1 if vr is None else vr,
        np.zeros(0, bool) if inlier is None else inlier, z1 if ranges is None else ranges,
    )


class EgoMotionEstimator:
    """Doppler ego-motion of one downward radar (module docstring); buffers reused.

    ``estimate(cube, altitude_m=None)``: one frame (complex64 (loops, 12, samples)); with a
    valid altitude ``h``, range bins more than ``floor_margin_bins`` below it (airframe,
    leakage) and beyond ``2 h`` less ``ghost_margin_bins`` (the floor-airframe-floor
    multipath, at twice the range with twice the doppler) are not candidates. Never raises
    on a bad frame. ``stage_ns``: the duration of each stage of the last call
    (:data:`EGO_STAGES`, ns).
    """

    def __init__(self, radar: RadarConfig, config: EgoMotionConfig | None = None) -> None:
        cfg = config or EgoMotionConfig()
        self.radar, self.config = radar, cfg
        self.loops, self.samples = radar.loops_per_frame, radar.samples
        self.dr = radar.range_resolution_m
        bias = radar.range_bias_m
        max_r = radar.usable_range_m if cfg.max_range_m is None else cfg.max_range_m
        k0 = max(1, math.ceil((cfg.min_range_m + bias) / self.dr))
        k1 = min(self.samples - 1, math.floor((max_r + bias) / self.dr))
        self.bins = np.arange(k0, k1 + 1)
        self.range_m = self.bins * self.dr - bias
        self._window = np.hanning(self.samples).astype(np.float32)
        channels = radar.num_virtual
        self._windowed = np.empty((self.loops, channels, self.samples), np.complex64)
        self._ranged = np.empty((self.loops, channels, self.bins.size), np.complex64)
        self._rows = RealRows(self.loops)
        self._real = np.empty((self.loops, 2 * channels * self.bins.size), np.float32)
        self._spec = np.empty_like(self._ranged)
        self._flat = np.empty(self.loops * self.bins.size, np.float32)
        self._scratch = np.empty(2 * self.bins.size, np.float32)
        positions = radar.board_spec.virtual_positions(radar.tx_order)
        keep = [s * radar.board_spec.num_rx + rx for s in range(radar.num_tx)
                for rx in radar.rx_indices]
        positions = positions[keep]
        self._pairs = lag_pairs(positions)
        self._pos_rows = positions[:, 0].astype(np.int64)
        self._pos_cols = positions[:, 1].astype(np.int64)
        self._slot = (np.arange(positions.shape[0]) // radar.num_rx).astype(np.float64)
        self._tc_over_tl = radar.chirp_period_us / radar.loop_time_us
        self.v_scale = radar.wavelength_m / (2.0 * radar.loop_time_us * 1e-6)  # m/s per cyc/loop
        self.v_max_m_s = radar.wavelength_m / (4.0 * radar.loop_time_us * 1e-6)
        self._ratio = 10.0 ** (cfg.snr_db / 10.0)
        self._u = np.empty((cfg.max_cells, 3))
        self._f = np.empty(cfg.max_cells)
        self._r = np.empty(cfg.max_cells, np.int64)
        self._w = np.empty(cfg.max_cells)
        self._fit = np.empty(9)
        self.stage_ns = np.zeros(len(EGO_STAGES), dtype=np.int64)
        warm_up()

    def estimate_frame(self, frame: RadarFrame, altitude_m: float | None = None
                       ) -> EgoMotionEstimate:
        """:meth:`estimate` of an assembled frame; frames with zero-filled bytes are invalid."""
        return self.estimate(frame.cube, altitude_m, gappy=frame.has_gaps or not frame.complete)

    def estimate(self, cube: np.ndarray, altitude_m: float | None = None,
                 gappy: bool = False) -> EgoMotionEstimate:
        """The ego-motion of one frame (module docstring)."""
        cfg, clock = self.config, time.perf_counter_ns
        t0 = clock()
        reason = cube_problem(cube, "down", DOWN_CHANNELS, self.samples,
                              (self.loops, self.loops), gappy)
        if not reason:
            total = float(np.sum(cube.view(np.float32)))  # NaN / inf propagate
            reason = values_problem("down", complex(total), total != 0.0 or bool(cube.any()))
        t1 = clock()
        if reason:
            self.stage_ns[:] = (t1 - t0, 0, 0, 0)
            return _invalid(reason)
        np.multiply(cube, self._window, out=self._windowed)
        ranged = scipy.fft.fft(self._windowed, axis=2, overwrite_x=True, workers=1)
        np.copyto(self._ranged, ranged[:, :, self.bins[0]:self.bins[-1] + 1])
        t2 = clock()
        rows = self._rows
        np.matmul(rows.matrix, self._ranged.view(np.float32).reshape(self.loops, -1),
                  out=self._real)
        spec = self._spec
        real_rows_spectrum(self._real, rows.half, rows.mirrored,
                           spec.view(np.float32).reshape(self.loops, -1))
        min_bin, ghost_free_m = 0, math.inf
        if altitude_m is not None and math.isfinite(altitude_m):
            below = int(np.searchsorted(self.range_m, altitude_m - cfg.floor_margin_bins * self.dr))
            min_bin = min(below, self.bins.size - 1)
            ghost_free_m = 2.0 * altitude_m - cfg.ghost_margin_bins * self.dr
        t3 = clock()
        xa, xb, ya, yb = self._pairs
        width = self.bins.size - min_bin
        flat = self._flat[: self.loops * width]
        cell_power(spec.view(np.float32), min_bin, self._scratch[: 2 * width], flat)
        n = ego_cells(spec, flat, min_bin, self._slot, self._tc_over_tl, xa, xb, ya, yb,
                      cfg.pitch_half_wavelengths, self._ratio, cfg.max_cells,
                      self._u, self._f, self._r, self._pos_cols, self._pos_rows,
                      cfg.refine_iterations)
        u, vr = self._u[:n], self._f[:n] * self.v_scale
        ranges = self.range_m[self._r[:n]]
        direct = self._direct_cells(u, vr, ranges, ghost_free_m)
        if direct is not None:
            u, vr, ranges = u[direct], vr[direct], ranges[direct]
            n = int(direct.sum())
        robust_fit(u, -vr, cfg.iterations, cfg.min_scale_m_s, cfg.oblique, self._w[:n],
                   self._fit)
        t4 = clock()
        self.stage_ns[:] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3)
        return self._result(n, u.copy(), vr.copy(), self._w[:n] > 0, ranges)

    def _direct_cells(self, u: np.ndarray, vr: np.ndarray, ranges: np.ndarray,
                      ghost_free_m: float) -> np.ndarray | None:
        """Which cells are the floor's direct returns, not the floor-airframe-floor ghost:
        the ghost of a floor point appears at twice its range with twice its doppler, so
        the cells nearer than ``ghost_free_m`` (2 h less a margin) have none. A fit to those
        predicts every cell's direct ``-v_r``; a cell beyond that is kept when its ``-v_r``
        lies nearer the prediction than twice it. None: no cell lies beyond, or too few lie
        nearer to fit (then all are used)."""
        cfg = self.config
        near = ranges <= ghost_free_m
        if near.all() or int(near.sum()) < cfg.min_inliers:
            return None
        k = int(near.sum())
        robust_fit(u[near], -vr[near], cfg.iterations, cfg.min_scale_m_s, cfg.oblique,
                   self._w[:k], self._fit)
        if self._fit[8] == 0.0:
            return None
        predicted = u @ self._fit[:3]
        return near | (np.abs(-vr - predicted) <= np.abs(-vr - 2.0 * predicted))

    def _result(self, n: int, u: np.ndarray, vr: np.ndarray, inlier: np.ndarray,
                ranges: np.ndarray) -> EgoMotionEstimate:
        cfg, fit = self.config, self._fit
        cells = (u, vr, inlier, ranges)
        if n < cfg.min_inliers:
            return _invalid(f"ego-motion: {n} floor cells above {cfg.snr_db:g} dB, need "
                            f"{cfg.min_inliers}", n, 0, math.nan, *cells)
        if fit[8] == 0.0:
            return _invalid("ego-motion: singular cell geometry", n, 0, math.nan, *cells)
        k, resid, spread = int(fit[4]), float(fit[3]), float(fit[5])
        sigma, k_obl = float(fit[6]), int(fit[7])
        vx, vy, vz = float(fit[0]), float(fit[1]), float(fit[2])

        def bad(why: str) -> EgoMotionEstimate:
            return _invalid(f"ego-motion: {why}", n, k, resid, *cells)

        if k < cfg.min_inliers:
            return bad(f"{k} inliers of {n} cells, need {cfg.min_inliers}")
        if not spread >= cfg.min_spread:
            return bad(f"cell directions span too little (eigenvalue {spread:.2g} < "
                       f"{cfg.min_spread:g})")
        if not resid <= cfg.max_residual_m_s:
            return bad(f"residual {resid:.3f} m/s > {cfg.max_residual_m_s:g} m/s")
        if k_obl < cfg.min_oblique:
            return bad(f"{k_obl} oblique inliers (|u_xy| >= {cfg.oblique:g}), need "
                       f"{cfg.min_oblique}")
        if not sigma <= cfg.max_sigma_m_s:
            return bad(f"standard error {sigma:.3f} m/s > {cfg.max_sigma_m_s:g} m/s (cells "
                       "too close together or too scattered)")
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if not speed < self.v_max_m_s:
            return bad(f"speed {speed:.2f} m/s outside the doppler ambiguity "
                       f"+-{self.v_max_m_s:.2f} m/s")
        conf = min(1.0, k / cfg.full_inliers) * max(0.0, 1.0 - sigma / cfg.max_sigma_m_s)
        return EgoMotionEstimate(vx, vy, vz, resid, sigma, k, n, conf, True, "", *cells)
