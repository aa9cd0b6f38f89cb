"""Compiled (numba) cube assembly: raw LVDS words -> calibrated complex64 cube in one pass.

:func:`assemble_complex` computes what :func:`onboard_agent.radar.raw.decode_frame` followed
by :meth:`onboard_agent.radar.cube.CubeAssembler.calibrate` compute for the complex formats:
bit for bit with the boards' +-1 channel factors, within a float32 rounding (numpy's complex
product may round differently) for arbitrary ones; ``tests/radar`` checks both.
Compiled on first use (cached on disk when the package directory is writable);
:func:`warm_up` compiles it ahead of a flight (once per process).
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit


@njit(cache=True)
def assemble_complex(
    words: np.ndarray, iq_swap: bool, bits: int, gains: np.ndarray, perm: np.ndarray,
    out: np.ndarray,
) -> None:
    """``words``: int16 (loops, channels, samples // 2, 4), the complex1x/complex2x LVDS
    order (two I words, then two Q words; Q first with ``iq_swap``), ``bits``-bit codes.
    ``gains``: float32 (channels, 2) = complex factor (re, im) of each source channel;
    ``perm[v]``: source channel of output channel ``v``. ``out``: float32 (loops, channels,
    2 * samples), the float view of the complex64 cube:
    ``out[l, v, s] = gains[perm[v]] * (I + jQ)[l, perm[v], s]``."""
    loops, channels, pairs = words.shape[0], words.shape[1], words.shape[2]
    mask, sign, full = (1 << bits) - 1, 1 << (bits - 1), 1 << bits
    qi, ii = (0, 2) if iq_swap else (2, 0)
    for v in range(channels):
        src = perm[v]
        g_re, g_im = gains[src, 0], gains[src, 1]
        for loop in range(loops):
            w, o = words[loop, src], out[loop, v]
            for k in range(pairs):
                for t in range(2):
                    i = int(w[k, ii + t]) & mask
                    q = int(w[k, qi + t]) & mask
                    if i & sign:
                        i -= full
                    if q & sign:
                        q -= full
                    fi, fq = np.float32(i), np.float32(q)
                    j = 4 * k + 2 * t
                    o[j] = g_re * fi - g_im * fq
                    o[j + 1] = g_re * fq + g_im * fi


@njit(cache=True)
def health_pass(cube: np.ndarray, inv_gains: np.ndarray, lo: float, hi: float,
                prev: np.ndarray, power: np.ndarray) -> tuple[int, bool, bool]:
    """One pass of :class:`onboard_agent.radar.health.InputHealth` over ``cube``, float32
    (loops, channels, 2 * samples) (the float view of complex64; real formats included).

    Returns (ADC values at the rails, the cube equals ``prev``, all loops equal the first)
    and fills ``power[l, n]`` = sum over channels of ``|x[l, c, n]|^2``. ``inv_gains``
    (channels, 2): 1 / channel factor (re, im), the raw code of a value is
    ``value * inv_gain``; rails: ``<= lo`` or ``>= hi``. ``prev`` is overwritten by ``cube``.
    """
    loops, channels, width = cube.shape
    rails = 0
    same_prev = True
    same_loops = True
    power[:, :] = 0.0
    for lp in range(loops):
        for c in range(channels):
            gr, gi = inv_gains[c, 0], inv_gains[c, 1]
            for k in range(0, width, 2):
                re, im = cube[lp, c, k], cube[lp, c, k + 1]
                rr = re * gr - im * gi
                ri = re * gi + im * gr
                if rr <= lo or rr >= hi:
                    rails += 1
                if ri <= lo or ri >= hi:
                    rails += 1
                power[lp, k // 2] += re * re + im * im
                if same_prev and (prev[lp, c, k] != re or prev[lp, c, k + 1] != im):
                    same_prev = False
                if same_loops and (cube[0, c, k] != re or cube[0, c, k + 1] != im):
                    same_loops = False
                prev[lp, c, k] = re
                prev[lp, c, k + 1] = im
    return rails, same_prev, same_loops


@functools.cache
def warm_up() -> None:
    """Compile the kernel (or load it from the cache) for the types cube assembly uses."""
    words = np.zeros((1, 1, 1, 4), np.int16)
    frozen = np.frombuffer(bytes(8), np.int16).reshape(1, 1, 1, 4)  # received bytes: read-only
    for w in (words, frozen):
        assemble_complex(w, False, 16, np.ones((1, 2), np.float32), np.zeros(1, np.intp),
                         np.empty((1, 1, 4), np.float32))
    health_pass(np.zeros((1, 1, 4), np.float32), np.ones((1, 2), np.float32), -1.0, 1.0,
                np.zeros((1, 1, 4), np.float32), np.zeros((1, 2), np.float64))
