"""Compiled (numba) loops of the downward update where numpy would pass over memory twice
(or spend more time dispatching small array operations than computing).

The kernels compute what the numpy expressions in their docstrings compute (float32, sums
in another order; they take float views of the complex64 arrays); ``tests/dsp`` checks them
against the plain reference. They are compiled on first use (about a second, cached on disk when the
package directory is writable); :func:`warm_up` compiles them ahead of a flight (once per process).
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True)
def beams(
    cube: np.ndarray,
    pair_a: np.ndarray,
    pair_b: np.ndarray,
    k: int,
    window: np.ndarray,
    boresight: np.ndarray,
    elements: np.ndarray,
) -> complex:
    """One pass over a downward cube, float views: ``cube`` (loops, channels, 2 * samples).

    In complex terms: ``boresight[l] = cube[l].sum(axis=0) * window`` and
    ``elements[l, e] = x - x.mean()`` with ``x = (cube[l, pair_a[e]] + cube[l, pair_b[e]])[::k]``.
    Returns the sum of all unwindowed boresight samples (non-finite when any sample is).
    """
    loops, channels, width = cube.shape
    n_el, n_sub = elements.shape[1], elements.shape[2] // 2
    scale = np.float32(1.0 / n_sub)
    total_re, total_im = 0.0, 0.0  # float64 accumulators
    for loop in range(loops):
        c, row = cube[loop], boresight[loop]
        for i in range(width):
            row[i] = c[0, i]
        for ch in range(1, channels):
            for i in range(width):
                row[i] += c[ch, i]
        sum_re, sum_im = np.float32(0.0), np.float32(0.0)  # per loop, in float32
        for j in range(width // 2):
            sum_re += row[2 * j]
            sum_im += row[2 * j + 1]
            row[2 * j] *= window[j]
            row[2 * j + 1] *= window[j]
        total_re += float(sum_re)
        total_im += float(sum_im)
        for e in range(n_el):
            a, b, out = c[pair_a[e]], c[pair_b[e]], elements[loop, e]
            mean_re, mean_im = np.float32(0.0), np.float32(0.0)
            for j in range(n_sub):
                re, im = a[2 * j * k] + b[2 * j * k], a[2 * j * k + 1] + b[2 * j * k + 1]
                out[2 * j], out[2 * j + 1] = re, im
                mean_re += re
                mean_im += im
            mean_re *= scale
            mean_im *= scale
            for j in range(n_sub):
                out[2 * j] -= mean_re
                out[2 * j + 1] -= mean_im
    return complex(total_re, total_im)


@njit(cache=True, fastmath=True)
def lag_sums(rows: np.ndarray, block: int, out: np.ndarray) -> None:
    """Lag sums of uniform-array snapshots, float view in and out.

    ``rows`` float32 (R, 2 * E * block): each row is E elements of ``block`` complex samples
    (interleaved re, im). ``out`` float32 (R, 2 * E): ``[Re rho_0, Im rho_0, ..., Im rho_E-1]``
    with ``rho_m = np.vecdot(x[m * block:], x[:(E - m) * block])`` (conjugating the first),
    ``x`` the complex row.
    """
    n_rows = rows.shape[0]
    n_el = out.shape[1] // 2
    for r in range(n_rows):
        x = rows[r]
        for m in range(n_el):
            a = x[2 * m * block :]  # element m onwards, against element 0 onwards
            re = np.float32(0.0)
            im = np.float32(0.0)
            for i in range((n_el - m) * block):  # conj(a) b = ar br + ai bi + j (ar bi - ai br)
                ar, ai, br, bi = a[2 * i], a[2 * i + 1], x[2 * i], x[2 * i + 1]
                re += ar * br + ai * bi
                im += ar * bi - ai * br
            out[r, 2 * m] = re
            out[r, 2 * m + 1] = im


@njit(cache=True, fastmath=True)
def mirror_rows_2d(
    z: np.ndarray, half1: int, mirrored1: int, half2: int, mirrored2: int, out: np.ndarray
) -> None:
    """Outputs of a 2-D DFT from its real-rows products along both axes, float views.

    ``z`` (n1, n2, 2 * cols) holds the real-rows products along both axes: with ``P = z[k1,
    k2]`` (cosine, cosine), ``Q = z[half1 + k1, k2]`` (sine along axis 0), ``R = z[k1, half2 +
    k2]`` and ``T = z[half1 + k1, half2 + k2]``, the output for signs ``s1, s2`` (+1 at row
    ``k``, -1 at its mirror ``half + k``) is ``P - s1 s2 T - j (s1 Q + s2 R)``.
    """
    width = z.shape[2]
    for k1 in range(half1 + 1):
        m1 = half1 + k1
        sin1 = 1 <= k1 <= mirrored1
        for k2 in range(half2 + 1):
            m2 = half2 + k2
            sin2 = 1 <= k2 <= mirrored2
            if sin1 and sin2:
                for j in range(width // 2):
                    i = 2 * j
                    pr, pi = z[k1, k2, i], z[k1, k2, i + 1]
                    qr, qi = z[m1, k2, i], z[m1, k2, i + 1]
                    rr, ri = z[k1, m2, i], z[k1, m2, i + 1]
                    tr, ti = z[m1, m2, i], z[m1, m2, i + 1]
                    out[k1, k2, i] = pr - tr + qi + ri
                    out[k1, k2, i + 1] = pi - ti - qr - rr
                    out[m1, k2, i] = pr + tr - qi + ri
                    out[m1, k2, i + 1] = pi + ti + qr - rr
                    out[k1, m2, i] = pr + tr + qi - ri
                    out[k1, m2, i + 1] = pi + ti - qr + rr
                    out[m1, m2, i] = pr - tr - qi - ri
                    out[m1, m2, i + 1] = pi - ti + qr + rr
            elif sin1:
                for j in range(width // 2):
                    i = 2 * j
                    pr, pi = z[k1, k2, i], z[k1, k2, i + 1]
                    qr, qi = z[m1, k2, i], z[m1, k2, i + 1]
                    out[k1, k2, i] = pr + qi
                    out[k1, k2, i + 1] = pi - qr
                    out[m1, k2, i] = pr - qi
                    out[m1, k2, i + 1] = pi + qr
            elif sin2:
                for j in range(width // 2):
                    i = 2 * j
                    pr, pi = z[k1, k2, i], z[k1, k2, i + 1]
                    rr, ri = z[k1, m2, i], z[k1, m2, i + 1]
                    out[k1, k2, i] = pr + ri
                    out[k1, k2, i + 1] = pi - rr
                    out[k1, m2, i] = pr - ri
                    out[k1, m2, i + 1] = pi + rr
            else:
                out[k1, k2, :] = z[k1, k2, :]


@njit(cache=True, fastmath=True)
def range_power(spectrum: np.ndarray, out: np.ndarray) -> None:
    """``out[r] = sum_l |spectrum[l, r]|^2`` for ``r < out.size``, float view
    ``spectrum`` (loops, 2 * samples)."""
    loops = spectrum.shape[0]
    bins = out.size
    out[:] = 0.0
    for loop in range(loops):
        for r in range(bins):
            re, im = spectrum[loop, 2 * r], spectrum[loop, 2 * r + 1]
            out[r] += re * re + im * im


@njit(cache=True, fastmath=True)
def area_heatmap(
    log_power: np.ndarray,
    row_ptr: np.ndarray,
    row_index: np.ndarray,
    row_weight: np.ndarray,
    cols_t: np.ndarray,
    lo: float,
    scale: float,
    acc: np.ndarray,
    out: np.ndarray,
) -> None:
    """Area resize of both channels and the map to [0, 1], row weights in CSR form.

    ``log_power`` (rows_in, channels * angles); output row ``m`` is the sum over ``t`` in
    ``row_ptr[m]..row_ptr[m + 1]`` of ``row_weight[t] * log_power[row_index[t]]``; then per
    channel ``@ cols_t`` (angles, N); ``out[ch, m] = clip((. - lo) * scale, 0, 1)``. ``acc``
    is float32 scratch of ``log_power.shape[1]`` (passed in: no allocation per call).
    """
    channels, rows, cols = out.shape
    angles = cols_t.shape[0]
    for m in range(rows):
        acc[:] = 0.0
        for t in range(row_ptr[m], row_ptr[m + 1]):
            r, w = row_index[t], row_weight[t]
            for j in range(acc.size):
                acc[j] += w * log_power[r, j]
        for ch in range(channels):
            for c in range(cols):
                v = np.float32(0.0)
                for i in range(angles):
                    v += acc[ch * angles + i] * cols_t[i, c]
                out[ch, m, c] = min(max((v - lo) * scale, 0.0), 1.0)


@njit(cache=True)
def baseline_fit(h: np.ndarray, v_r: np.ndarray, sin_t: np.ndarray, cos_t: np.ndarray,
                 scale: float, out: np.ndarray) -> None:
    """The physics baseline of one heatmap (:func:`onboard_agent.dsp.flow_quality.
    baseline_velocity`, float64 as there): ``h`` (2, M, N) float32, ``v_r`` (M,), ``sin_t``
    and ``cos_t`` (N,) of the column angles, ``scale`` = sharpness * log span. Per axis c:
    ``out[c] = (a, b, contrast, residual)`` of the fit ``v_r = a sin + b cos`` to the
    power-weighted doppler ridge."""
    channels, m, n = h.shape
    p = np.empty((m, n))
    col_w, ridge = np.empty(n), np.empty(n)
    for ch in range(channels):
        x = h[ch].astype(np.float64)
        peak = x.max()
        contrast = peak - np.median(x)
        for i in range(m):
            for j in range(n):
                p[i, j] = np.exp(scale * (x[i, j] - peak))
        floor = np.median(p)
        for j in range(n):
            w_sum, r_sum = 0.0, 0.0
            for i in range(m):
                w = p[i, j] - floor
                if w > 0.0:
                    w_sum += w
                    r_sum += w * v_r[i]
            col_w[j] = w_sum
            ridge[j] = r_sum / w_sum if w_sum > 0.0 else r_sum
        a11 = a12 = a22 = r1 = r2 = total = 0.0
        for j in range(n):
            sw, cw = col_w[j] * sin_t[j], col_w[j] * cos_t[j]
            a11 += sw * sin_t[j]
            a12 += sw * cos_t[j]
            a22 += cw * cos_t[j]
            r1 += sw * ridge[j]
            r2 += cw * ridge[j]
            total += col_w[j]
        det = a11 * a22 - a12 * a12
        a = b = 0.0
        if det > 1e-12 * max(a11 * a22, 1e-300):
            a = (a22 * r1 - a12 * r2) / det
            b = (a11 * r2 - a12 * r1) / det
        misfit = 0.0
        for j in range(n):
            d = ridge[j] - (a * sin_t[j] + b * cos_t[j])
            misfit += col_w[j] * d * d
        out[ch, 0], out[ch, 1], out[ch, 2] = a, b, contrast
        out[ch, 3] = np.sqrt(misfit / (total if total > 0.0 else 1.0))


@functools.cache
def warm_up() -> None:
    """Compile the kernels (or load them from the cache) for the types the DSP uses."""
    cube, index = np.zeros((1, 2, 8), dtype=np.float32), np.zeros(1, dtype=np.int64)
    window, bore, elements = np.ones(4, np.float32), np.empty((1, 8), np.float32), np.empty(
        (1, 1, 4), np.float32
    )
    beams(cube, index, index, 2, window, bore, elements)
    z2 = np.zeros((3, 3, 2), np.float32)
    mirror_rows_2d(z2, 1, 1, 1, 1, np.empty_like(z2))
    range_power(np.zeros((1, 4), np.float32), np.empty(2, np.float32))
    ptr, idx = np.array([0, 1], np.int64), np.zeros(1, np.int64)
    area_heatmap(
        np.zeros((1, 2), np.float32), ptr, idx, np.ones(1, np.float32), np.ones((1, 1), np.float32),
        0.0, 1.0, np.empty(2, np.float32), np.empty((2, 1, 1), np.float32),
    )
    lag_sums(np.zeros((1, 4), np.float32), 1, np.empty((1, 4), np.float32))
    one = np.ones(1)
    baseline_fit(np.zeros((2, 1, 1), np.float32), one, one, one, 1.0, np.empty((2, 4)))
