"""Area interpolation matrices and the chirp FIFO: properties against plain versions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard_agent.dsp import ChirpFifo
from onboard_agent.dsp.dft import DopplerDft, coprime_split, largest_prime_factor
from onboard_agent.dsp.geometry import angle_grid_deg, doppler_axis_hz, sector_columns
from onboard_agent.dsp.reference import area_resize
from onboard_agent.dsp.resize import area_axis, area_weights


@settings(max_examples=60, deadline=None)
@given(n_in=st.integers(1, 200), n_out=st.integers(1, 64))
def test_area_weights_are_overlap_averages(n_in: int, n_out: int) -> None:
    w = area_weights(n_in, n_out)
    assert w.shape == (n_out, n_in) and (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)  # constants stay constant
    # every input pixel contributes its area in total: mean is preserved
    np.testing.assert_allclose(w.sum(axis=0), n_out / n_in, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    rows=st.integers(1, 40), cols=st.integers(1, 40), n_r=st.integers(1, 200),
    n_c=st.integers(1, 50), seed=st.integers(0, 99),
)
def test_matrix_resize_equals_supersampling(rows, cols, n_r, n_c, seed) -> None:
    img = np.random.default_rng(seed).uniform(0, 1, (n_r, n_c))
    fast = area_weights(n_r, rows) @ img @ area_weights(n_c, cols).T
    np.testing.assert_allclose(fast, area_resize(img, rows, cols), atol=1e-12)


def test_integer_shrink_is_block_mean_and_axis_centres() -> None:
    img = np.arange(24.0).reshape(6, 4)
    np.testing.assert_allclose(area_resize(img, 3, 2), img.reshape(3, 2, 2, 2).mean(axis=(1, 3)))
    np.testing.assert_allclose(area_axis(np.arange(6.0), 3), [0.5, 2.5, 4.5])
    np.testing.assert_allclose(area_axis(np.arange(3.0), 6), [-0.25, 0.25, 0.75, 1.25, 1.75, 2.25])


@settings(max_examples=60, deadline=None)
@given(size=st.integers(1, 50), batches=st.lists(st.integers(1, 80), min_size=1, max_size=12))
def test_fifo_holds_the_newest_loops(size: int, batches: list[int]) -> None:
    fifo = ChirpFifo(size, (2,), np.int64)
    history = np.zeros((0, 2), np.int64)
    count = 0
    for n in batches:
        rows = np.stack([np.arange(count, count + n)] * 2, axis=1)
        count += n
        fifo.push(rows)
        history = np.concatenate([history, rows])[-size:]
        assert fifo.filled == len(history) and fifo.full == (len(history) == size)
        # storage order is time order rotated by head (once full)
        if fifo.full:
            np.testing.assert_array_equal(np.roll(fifo.data, -fifo.head, axis=0), history)
    fifo.reset()
    assert fifo.filled == 0 and not fifo.full


def test_grids_and_axes() -> None:
    np.testing.assert_allclose(angle_grid_deg(60, 6), np.arange(-60, 61, 6))
    assert angle_grid_deg(45, 1).size == 91
    left, center, right = sector_columns(angle_grid_deg(45, 1))
    assert (left.start, left.stop, center.start, center.stop, right.start, right.stop) == (
        0, 30, 30, 61, 61, 91)
    f = doppler_axis_hz(5, 1e-3)
    np.testing.assert_allclose(f, [-400, -200, 0, 200, 400])
    assert doppler_axis_hz(4, 1e-3)[2] == 0.0


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 240), cols=st.integers(1, 6), seed=st.integers(0, 99))
def test_doppler_dft_equals_fft_in_ring_order(n: int, cols: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = (rng.standard_normal((n, cols)) + 1j * rng.standard_normal((n, cols))).astype(np.complex64)
    dft = DopplerDft(n, (cols,))
    stored = np.empty_like(x)
    stored[dft.order] = x  # how the FIFO stores ring position p
    got = dft(stored)
    want = np.fft.fft(x.astype(np.complex128), axis=0)[dft.bins]
    np.testing.assert_allclose(got, want, atol=2e-5 * np.abs(want).max())
    assert dft.split is None or largest_prime_factor(n) >= 23
    np.testing.assert_array_equal(np.sort(dft.bins), np.arange(n))


def test_dft_splits_and_permuted_fifo() -> None:
    assert coprime_split(185) == (5, 37) and coprime_split(128) is None
    assert DopplerDft(185, (1,)).split == (5, 37) and DopplerDft(132, (1,)).split is None
    order = DopplerDft(111, (1,)).order
    fifo = ChirpFifo(111, (1,), np.int64, order=order)
    for start in range(0, 300, 37):
        fifo.push(np.arange(start, start + 37)[:, None])
    ring = np.empty_like(fifo.data)
    ring[:] = fifo.data[order]  # ring position p lives at data[order[p]]
    np.testing.assert_array_equal(np.roll(ring[:, 0], -fifo.head), np.arange(333 - 111, 333))
    with pytest.raises(ValueError, match="permutation"):
        ChirpFifo(3, (1,), np.int64, order=np.array([0, 0, 1]))
