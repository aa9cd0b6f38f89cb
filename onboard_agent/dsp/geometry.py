"""Array conventions the DSP shares with the rest of the system (architecture.md 4.1 / 4.2).

Angle grids, the downward X / Y sub-array channel pairs, steering vectors, the forward
radar's element positions and sector columns, and the doppler axis. Angles are in degrees,
positive toward increasing element index (downward: +X along columns, +Y along rows;
forward: to the vehicle's right). The steering convention is that of docs/dsp.md
(Inputs and conventions): ``a_k(theta) = exp(-j pi p_k sin theta)`` for an element at ``p_k`` half
wavelengths, which matches the phase model of section 5.2 (an element closer to the target
has the smaller phase).
"""

from __future__ import annotations

import numpy as np

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.sectors import SECTOR_EDGE_DEG

# Element k of each downward sub-array is the sum of two cube channels (0-based indices of the
# 1-based numbering in architecture.md 4.1): X = channels 1,4,5,8 + 2,3,6,7 (element k = column k),
# Y = channels 5,6,9,10 + 8,7,12,11 (element k = row k).
X_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (3, 2), (4, 5), (7, 6))
Y_PAIRS: tuple[tuple[int, int], ...] = ((4, 7), (5, 6), (8, 11), (9, 10))
SUBARRAY_PAIRS: tuple[tuple[tuple[int, int], ...], ...] = (X_PAIRS, Y_PAIRS)
SUBARRAY_SIZE = 4
DOWN_CHANNELS = 12
FRONT_CHANNELS = 8

_ANGLE_EPS = 1e-9


def angle_grid_deg(theta_max_deg: float, theta_res_deg: float) -> np.ndarray:
    """Angles -theta_max .. +theta_max inclusive in steps of theta_res (deg), float64."""
    n = 2 * round(theta_max_deg / theta_res_deg) + 1
    return -theta_max_deg + theta_res_deg * np.arange(n, dtype=np.float64)


def steering(positions: np.ndarray, angles_deg: np.ndarray) -> np.ndarray:
    """Steering matrix ``a[i, k] = exp(-j pi p_k sin theta_i)``, complex128 (angles, elements).

    ``positions`` are element positions in half wavelengths along the array axis.
    """
    s = np.sin(np.deg2rad(np.asarray(angles_deg, dtype=np.float64)))
    return np.exp(-1j * np.pi * np.outer(s, np.asarray(positions, dtype=np.float64)))


def front_positions(front: RadarConfig) -> np.ndarray:
    """Azimuth positions (half wavelengths, increasing to the right) of the forward channels.

    The board's virtual-array columns for the configured chirp order, from 0. Cube assembly
    already mirrors ``azimuth_flip`` boards, so cube channels are in this order on every
    board (architecture.md 4.2).
    """
    cols = front.board_spec.virtual_positions(front.tx_order)[:, 1].astype(np.float64)
    return cols - cols.min()


def sector_columns(angles_deg: np.ndarray) -> tuple[slice, slice, slice]:
    """Column slices of the left / center / right sectors on an ascending angle grid."""
    a = np.asarray(angles_deg)
    left = np.flatnonzero(a < -SECTOR_EDGE_DEG - _ANGLE_EPS)
    center = np.flatnonzero(np.abs(a) <= SECTOR_EDGE_DEG + _ANGLE_EPS)
    right = np.flatnonzero(a > SECTOR_EDGE_DEG + _ANGLE_EPS)
    return tuple(  # type: ignore[return-value]
        slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)
        for idx in (left, center, right)
    )


def doppler_axis_hz(num_bins: int, loop_time_s: float) -> np.ndarray:
    """Doppler frequency (Hz) of each row after fftshift: ``(d - N//2) / (N T_loop)``.

    Negative rows (below the centre) are approaching scatterers (docs/dsp.md, Inputs and
    conventions).
    """
    return (np.arange(num_bins) - num_bins // 2) / (num_bins * loop_time_s)
