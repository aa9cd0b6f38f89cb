"""Input checks shared by the fast and reference paths: a reason string, never an exception.

The pipeline must not crash on a bad frame, so every check returns a human-readable reason
(empty when the cube is fine) naming the field, the value and the limit.
"""

from __future__ import annotations

import numpy as np


def cube_problem(
    cube: object,
    role: str,
    channels: int,
    samples: int,
    loops: tuple[int, int],
    gappy: bool,
) -> str:
    """Why ``cube`` cannot be processed (``""`` when it can); shape and dtype only.

    A cube is complex64 of shape (loops, channels, samples) with loops in the inclusive
    range ``loops``.
    ``gappy`` is the receiver's flag for frames with zero-filled (lost) bytes.
    """
    if gappy:
        return f"{role} frame flagged gappy (zero-filled samples from packet loss); skipped"
    if not isinstance(cube, np.ndarray):
        return f"{role} cube: expected a numpy array, got {type(cube).__name__}"
    if cube.dtype != np.complex64:
        return f"{role} cube: dtype {cube.dtype}, expected complex64"
    if cube.ndim != 3:
        return (
            f"{role} cube: {cube.ndim} dimensions {cube.shape}, expected "
            "(loops, channels, samples)"
        )
    n, ch, ns = cube.shape
    if ch != channels:
        return f"{role} cube: {ch} channels, the profile needs {channels}"
    if ns != samples:
        return f"{role} cube: {ns} samples per chirp, the profile's radar has {samples}"
    if not loops[0] <= n <= loops[1]:
        allowed = str(loops[0]) if loops[0] == loops[1] else f"{loops[0]}..{loops[1]}"
        return f"{role} cube: {n} loops, the profile allows {allowed}"
    return ""


def values_problem(role: str, total: complex, nonzero: bool) -> str:
    """Why the sample values are unusable, from the cube's channel sum (``""`` when fine).

    Any NaN or inf sample makes the sum over all samples non-finite; an all-zero channel sum
    means a frame lost entirely (zero-filled) without a gappy flag.
    """
    if not np.isfinite(total):
        return f"{role} cube: contains NaN or inf samples; skipped"
    if not nonzero:
        return f"{role} cube: all samples are zero (lost frame); skipped"
    return ""
