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
from numba import njit

from onboard_agent.dsp.checks import cube_problem, values_problem
from onboard_agent.dsp.dft import RealRows
from onboard_agent.dsp.geometry import DOWN_CHANNELS
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import RadarFrame

EGO_STAGES: tuple[str, ...] = ("check", "range", "doppler", "fit")
# Tukey biweight and Huber constants (95 % efficiency under Gaussian residuals)
_TUKEY_C = 4.685
_HUBER_C = 1.345
_MAD_TO_SIGMA = 1.4826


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


def lag_pairs(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Channel pairs one column apart (a, b: b = a + 1 column) and one row apart.

    ``positions`` (channels, 2) = (row, col) in the cube's channel order. Returns
    ``(x_a, x_b, y_a, y_b)`` int64 index arrays.
    """
    lookup = {(int(r), int(c)): i for i, (r, c) in enumerate(positions)}
    xs = [(i, lookup[(r, c + 1)]) for (r, c), i in lookup.items() if (r, c + 1) in lookup]
    ys = [(i, lookup[(r + 1, c)]) for (r, c), i in lookup.items() if (r + 1, c) in lookup]
    xa, xb = (np.array(v, dtype=np.int64) for v in zip(*xs, strict=True))
    ya, yb = (np.array(v, dtype=np.int64) for v in zip(*ys, strict=True))
    return xa, xb, ya, yb


@njit(cache=True)
def _solve3(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """Solve the 3x3 system ``a x = b`` (Cramer); ok False when singular."""
    det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
           - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
           + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
    x = np.zeros(3)
    scale = abs(a[0, 0] * a[1, 1] * a[2, 2]) + 1e-300
    if abs(det) < 1e-12 * scale:
        return x, False
    for k in range(3):
        m = a.copy()
        for i in range(3):
            m[i, k] = b[i]
        x[k] = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])) / det
    return x, True


@njit(cache=True)
def real_rows_spectrum(real: np.ndarray, half: int, mirrored: int, out: np.ndarray) -> None:
    """The complex DFT from the products with the real rows of :class:`~onboard_agent.dsp.dft.
    RealRows` (``real`` (n, 2 m) float32: rows ``C_0..C_half``, then ``S_1..S_mirrored``, each
    times the interleaved float view of the data): ``out`` (n, 2 m) float32 view of the
    spectrum in frequency order, ``Y_k = C_k x - j S_k x``, ``Y_{n-k} = C_k x + j S_k x``."""
    n, width = out.shape
    for k in range(half + 1):
        for j in range(width // 2):
            a, b = real[k, 2 * j], real[k, 2 * j + 1]
            if 1 <= k <= mirrored:
                c, d = real[half + k, 2 * j], real[half + k, 2 * j + 1]
                out[k, 2 * j], out[k, 2 * j + 1] = a + d, b - c
                out[n - k, 2 * j], out[n - k, 2 * j + 1] = a - d, b + c
            else:
                out[k, 2 * j], out[k, 2 * j + 1] = a, b


@njit(cache=True)
def _steer(cols: np.ndarray, rows: np.ndarray, pitch: float, ux: float, uy: float,
           out: np.ndarray) -> None:
    """``out[c] = exp(j pi d (col_c u_x + row_c u_y))`` for non-negative integer grid
    positions: products of powers of two unit phasors (two cos / sin pairs instead of one per
    channel)."""
    ex = complex(math.cos(math.pi * pitch * ux), math.sin(math.pi * pitch * ux))
    ey = complex(math.cos(math.pi * pitch * uy), math.sin(math.pi * pitch * uy))
    n = max(cols.max(), rows.max()) + 1
    px = np.empty(n, np.complex128)
    py = np.empty(n, np.complex128)
    px[0] = py[0] = 1.0
    for k in range(1, n):
        px[k] = px[k - 1] * ex
        py[k] = py[k - 1] * ey
    for c in range(cols.size):
        out[c] = px[cols[c]] * py[rows[c]]


@njit(cache=True)
def peak_refine(z: np.ndarray, cols: np.ndarray, rows: np.ndarray, pitch: float, ux: float,
                uy: float, iterations: int) -> tuple[float, float]:
    """Newton ascent of the 12-channel Bartlett power ``P(u) = |sum_c z_c exp(j pi d (col_c
    u_x + row_c u_y))|^2`` from ``(ux, uy)``; a step that does not raise ``P`` ends it.
    ``cols``, ``rows``: int64 grid positions."""
    best = -1.0
    ux_prev, uy_prev = ux, uy
    st = np.empty(z.size, np.complex128)
    for it in range(iterations + 1):
        s = 0j
        s0 = 0j
        s1 = 0j
        s00 = 0j
        s01 = 0j
        s11 = 0j
        _steer(cols, rows, pitch, ux, uy, st)
        for c in range(z.size):
            g0, g1 = math.pi * pitch * cols[c], math.pi * pitch * rows[c]
            e = z[c] * st[c]
            s += e
            s0 += g0 * e
            s1 += g1 * e
            s00 += g0 * g0 * e
            s01 += g0 * g1 * e
            s11 += g1 * g1 * e
        p = s.real * s.real + s.imag * s.imag
        if p <= best:
            return ux_prev, uy_prev
        best, ux_prev, uy_prev = p, ux, uy
        if it == iterations:
            break
        sc = np.conj(s)
        d0, d1 = -2.0 * (sc * s0).imag, -2.0 * (sc * s1).imag
        h00 = 2.0 * (np.conj(s0) * s0 - sc * s00).real
        h01 = 2.0 * (np.conj(s1) * s0 - sc * s01).real
        h11 = 2.0 * (np.conj(s1) * s1 - sc * s11).real
        det = h00 * h11 - h01 * h01
        if not (h00 < 0.0 and det > 0.0):
            break
        ux -= (h11 * d0 - h01 * d1) / det
        uy -= (h00 * d1 - h01 * d0) / det
    return ux_prev, uy_prev


@njit(cache=True, fastmath=True)
def cell_power(spec: np.ndarray, min_bin: int, scratch: np.ndarray, flat: np.ndarray) -> None:
    """``flat[d * width + r] = sum_c |H[d, c, min_bin + r]|^2`` (float32), the Hann-windowed
    power of every cell, from the float view ``spec`` (loops, channels, 2 * range bins) of
    the unwindowed doppler spectrum (``H_d = X_d / 2 - (X_{d-1} + X_{d+1}) / 4``, circular);
    ``scratch`` float32 (2 * width,)."""
    n_d, n_c, w2 = spec.shape
    lo = 2 * min_bin
    width = (w2 - lo) // 2
    half, quarter = np.float32(0.5), np.float32(0.25)
    for d in range(n_d):
        dm, dp = (d - 1) % n_d, (d + 1) % n_d
        scratch[:] = 0.0
        for c in range(n_c):
            a, b, e = spec[d, c], spec[dm, c], spec[dp, c]
            for j in range(lo, w2):
                v = half * a[j] - quarter * (b[j] + e[j])
                scratch[j - lo] += v * v
        for r in range(width):
            flat[d * width + r] = scratch[2 * r] + scratch[2 * r + 1]


@njit(cache=True)
def ego_cells(spec: np.ndarray, flat: np.ndarray, min_bin: int, slot: np.ndarray,
              tc_over_tl: float,
              x_a: np.ndarray, x_b: np.ndarray, y_a: np.ndarray, y_b: np.ndarray,
              pitch: float, threshold_ratio: float, max_cells: int,
              u_out: np.ndarray, f_out: np.ndarray, r_out: np.ndarray,
              cols: np.ndarray, rows: np.ndarray, refine: int) -> int:
    """Cells of one frame: ``spec`` (loops, channels, range bins) complex64, the unwindowed
    doppler spectrum (bin k = k / loops cycles per loop), ``flat`` its cell powers from range
    bin ``min_bin`` on (:func:`cell_power`). Writes each kept cell's direction
    ``u_out[i] = (u_x, u_y, u_z)``, reassigned frequency ``f_out[i]`` (cycles per loop, in
    [-0.5, 0.5)) and range bin ``r_out[i]``; returns the number of cells (module doc, steps
    2-6). Range bins below ``min_bin`` are not candidates."""
    n_d, n_c, n_r = spec.shape
    width = n_r - min_bin
    if width <= 0 or flat.size != n_d * width:
        return 0
    h = np.empty(n_c, np.complex128)
    hd = np.empty(n_c, np.complex128)
    st = np.empty(n_c, np.complex128)
    threshold = np.median(flat) * threshold_ratio
    k = min(max_cells, flat.size)
    cut = max(threshold, np.partition(flat, flat.size - k)[flat.size - k])
    cand = np.flatnonzero(flat >= cut)
    order = cand[np.argsort(flat[cand])[::-1]]
    n = 0
    for j in range(min(max_cells, order.size)):
        idx = order[j]
        p = float(flat[idx])
        if not p > threshold or p <= 0.0:
            break
        d, r = idx // width, idx % width + min_bin
        dm, dp = (d - 1) % n_d, (d + 1) % n_d
        num = 0.0
        for c in range(n_c):
            a_m, a_p = spec[dm, c, r], spec[dp, c, r]
            h[c] = 0.5 * spec[d, c, r] - 0.25 * (a_m + a_p)
            hd[c] = (a_m - a_p) * (-0.5j * math.pi / n_d)
            num += (hd[c] * np.conj(h[c])).imag
        fb = d / n_d
        if fb >= 0.5:
            fb -= 1.0
        f = fb - num / (2.0 * math.pi * p)
        f = (f + 0.5) % 1.0 - 0.5
        cx = 0j
        cy = 0j
        rot = -2.0 * math.pi * f * tc_over_tl
        for c in range(n_c):
            tdm = complex(math.cos(rot * slot[c]), math.sin(rot * slot[c]))
            h[c] *= tdm
            hd[c] *= tdm
        for k in range(x_a.size):
            cx += h[x_b[k]] * np.conj(h[x_a[k]])
        for k in range(y_a.size):
            cy += h[y_b[k]] * np.conj(h[y_a[k]])
        ux = -math.atan2(cx.imag, cx.real) / (math.pi * pitch)
        uy = -math.atan2(cy.imag, cy.real) / (math.pi * pitch)
        if refine > 0:
            ux, uy = peak_refine(h, cols, rows, pitch, ux, uy, refine)
            # the frequency of what the beam toward the peak holds (same pairing)
            y = 0j
            yd = 0j
            _steer(cols, rows, pitch, ux, uy, st)
            for c in range(n_c):
                y += h[c] * st[c]
                yd += hd[c] * st[c]
            py = y.real * y.real + y.imag * y.imag
            if py > 0.0:
                f = fb - (yd * np.conj(y)).imag / (2.0 * math.pi * py)
                f = (f + 0.5) % 1.0 - 0.5
        s = ux * ux + uy * uy
        if s >= 1.0:
            continue
        u_out[n, 0], u_out[n, 1], u_out[n, 2] = ux, uy, math.sqrt(1.0 - s)
        f_out[n] = f
        r_out[n] = r
        n += 1
    return n


@njit(cache=True)
def _inverse3(a: np.ndarray) -> np.ndarray:
    """Inverse of a 3x3 matrix (zeros when singular)."""
    inv = np.zeros((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        col, ok = _solve3(a, e)
        if not ok:
            return np.zeros((3, 3))
        inv[:, k] = col
    return inv


@njit(cache=True)
def robust_fit(u: np.ndarray, b: np.ndarray, iterations: int, min_scale: float,
               oblique: float, weight: np.ndarray, out: np.ndarray) -> None:
    """Fit ``b = u @ (vx, vy, vz)`` robustly (module doc, step 7); ``u`` (n, 3), ``b`` (n,).

    The residual scale of the weights is the MAD of the oblique cells (``u_x^2 + u_y^2 >=
    oblique^2``) when there are at least 5: cells near nadir have ``v_r ~ 0`` whatever the
    horizontal velocity, fit trivially and would otherwise shrink the scale until the cells
    that carry the horizontal velocity are rejected. Writes the final weights to ``weight``
    and ``out = [vx, vy, vz, rms residual of the oblique inliers, inliers, smallest
    eigenvalue of the inliers' u^T u / n, standard error of vx, vy (m/s), oblique inliers,
    ok]``."""
    n = b.size
    out[:] = 0.0
    for i in range(n):
        weight[i] = 1.0
    if n < 3:
        return
    x = np.zeros(3)
    res = np.empty(n)
    obl = np.zeros(n, np.bool_)
    n_obl = 0
    for i in range(n):
        obl[i] = u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1] >= oblique * oblique
        n_obl += obl[i]
    pick = np.empty(n)
    for it in range(iterations + 1):
        a = np.zeros((3, 3))
        rhs = np.zeros(3)
        for i in range(n):
            w = weight[i]
            if w <= 0.0:
                continue
            for p in range(3):
                rhs[p] += w * u[i, p] * b[i]
                for q in range(3):
                    a[p, q] += w * u[i, p] * u[i, q]
        x, ok = _solve3(a, rhs)
        if not ok:
            return
        for i in range(n):
            res[i] = b[i] - (u[i, 0] * x[0] + u[i, 1] * x[1] + u[i, 2] * x[2])
        if it == iterations:
            break
        m = 0
        for i in range(n):
            if obl[i] or n_obl < 5:
                pick[m] = abs(res[i])
                m += 1
        scale = _MAD_TO_SIGMA * np.median(pick[:m]) + min_scale
        tukey = it >= iterations // 3
        for i in range(n):
            z = abs(res[i]) / scale
            if tukey:
                t = z / _TUKEY_C
                weight[i] = (1.0 - t * t) ** 2 if t < 1.0 else 0.0
            else:
                weight[i] = 1.0 if z <= _HUBER_C else _HUBER_C / z
    g = np.zeros((3, 3))
    gw = np.zeros((3, 3))
    sw, sr, k, k_obl = 0.0, 0.0, 0, 0
    for i in range(n):
        w = weight[i]
        if w <= 0.0:
            continue
        k += 1
        if obl[i] or n_obl < 5:
            k_obl += obl[i]
            sw += w
            sr += w * res[i] * res[i]
        for p in range(3):
            for q in range(3):
                g[p, q] += u[i, p] * u[i, q]
                gw[p, q] += w * u[i, p] * u[i, q]
    if k < 3 or sw <= 0.0:
        return
    eig = np.linalg.eigvalsh(g / k)
    rms = math.sqrt(sr / sw)
    inv = _inverse3(gw)
    s = max(rms, min_scale)
    out[0], out[1], out[2] = x[0], x[1], x[2]
    out[3] = rms
    out[4] = k
    out[5] = eig[0]
    out[6] = s * math.sqrt(max(inv[0, 0], inv[1, 1], 0.0)) if inv[2, 2] != 0.0 else math.inf
    out[7] = k_obl
    out[8] = 1.0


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


_WARM = [False]


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) once per process, ahead of a
    flight, never on the first frame."""
    if _WARM[0]:
        return
    spec = np.zeros((4, 2, 3), np.complex64)
    spec[1, 0, 1] = 1.0
    idx = np.zeros(1, np.int64)
    u, f, r = np.empty((2, 3)), np.empty(2), np.empty(2, np.int64)
    flat = np.empty(12, np.float32)
    cell_power(spec.view(np.float32), 0, np.empty(6, np.float32), flat)
    ego_cells(spec, flat, 0, np.zeros(2), 0.3, idx, idx, idx, idx, 1.0, 1.0, 2, u, f, r,
              np.zeros(2, np.int64), np.zeros(2, np.int64), 2)
    real_rows_spectrum(np.zeros((3, 4), np.float32), 1, 1, np.empty((3, 4), np.float32))
    robust_fit(np.eye(3), np.ones(3), 2, 0.01, 0.1, np.empty(3), np.empty(9))
    _WARM[0] = True
