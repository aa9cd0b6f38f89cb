"""Area interpolation as a matrix: each output pixel is the overlap-weighted mean of the input.

Output pixel ``i`` of an axis resized from ``n_in`` to ``n_out`` covers the input interval
``[i s, (i + 1) s)`` with ``s = n_in / n_out``; its value is the mean of the input over that
interval (input pixel ``j`` covers ``[j, j + 1)``). This is OpenCV's INTER_AREA when both axes
shrink or both grow; for mixed resizes OpenCV switches to a two-tap variant, which this does
not copy (see docs/dsp.md).
"""

from __future__ import annotations

import numpy as np


def area_weights(n_in: int, n_out: int) -> np.ndarray:
    """Matrix ``W`` (n_out, n_in), float64, with ``resized = W @ x`` along one axis."""
    if n_in < 1 or n_out < 1:
        raise ValueError(f"area_weights: sizes must be >= 1, got {n_in} -> {n_out}")
    s = n_in / n_out
    lo = np.arange(n_out)[:, None] * s
    hi = lo + s
    j = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None)
    return overlap / s


def interval_weights(in_edges: np.ndarray, out_edges: np.ndarray) -> np.ndarray:
    """Matrix ``W`` (n_out, n_in), float64: ``W[i, j]`` = the fraction of output interval
    ``[out_edges[i], out_edges[i + 1])`` that input interval ``j`` covers (both in the same
    physical unit, ascending). A row sums to less than 1 where the input does not cover the
    output interval."""
    a = np.asarray(in_edges, dtype=np.float64)
    b = np.asarray(out_edges, dtype=np.float64)
    lo, hi = b[:-1, None], b[1:, None]
    overlap = np.clip(np.minimum(hi, a[None, 1:]) - np.maximum(lo, a[None, :-1]), 0.0, None)
    return overlap / (hi - lo)


def area_axis(values: np.ndarray, n_out: int) -> np.ndarray:
    """Coordinate at the centre of each resized pixel of a uniformly spaced axis."""
    v = np.asarray(values, dtype=np.float64)
    step = v[1] - v[0] if v.size > 1 else 0.0
    centres = (np.arange(n_out) + 0.5) * (v.size / n_out) - 0.5  # in input-pixel units
    return v[0] + centres * step
