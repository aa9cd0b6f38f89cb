"""The compiled kernels of the Doppler ego-motion estimator
(:mod:`onboard_agent.dsp.ego_motion`, whose docstring numbers the steps): channel pairs,
the doppler spectrum from real DFT rows, per-cell power, the candidate cells with their
reassigned frequency and direction of arrival (with Bartlett refinement), and the robust
fit. Units and frames as there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Tukey biweight and Huber constants (95 % efficiency under Gaussian residuals)
_TUKEY_C = 4.685
_HUBER_C = 1.345
_MAD_TO_SIGMA = 1.4826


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
