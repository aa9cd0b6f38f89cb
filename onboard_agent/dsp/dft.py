"""The doppler DFT over the FIFO's rows: prime-factor matrix products or an FFT.

pocketfft (scipy.fft) handles a transform length with a large prime factor (e.g. 185 =
5 x 37) with a slow generic pass. For ``N = N1 N2`` with coprime factors the Good-Thomas
mapping turns the length-N DFT into a 2-D ``N1 x N2`` DFT without twiddle factors, i.e. two
small matrix products, when the input rows are stored in the Ruritanian order (ring position
``p`` at slot ``(p / N2 mod N1) N2 + (p / N1 mod N2)``, inverses mod N1 / N2) and the output
row ``k1 N2 + k2`` is the frequency ``k`` with ``k = k1 mod N1``, ``k = k2 mod N2`` (CRT). The
FIFO stores its rows in that order, so no gather is needed. Other lengths use the FFT.

Each of the two small DFTs uses half the multiplications of a complex matrix
product: ``Y_k = C_k x - j S_k x`` and ``Y_{n-k} = C_k x + j S_k x`` with the real cosine and
sine rows, so a real matrix product of the ``n`` distinct rows (``C_0..C_{n/2}``,
``S_1..S_{(n-1)/2}``, :class:`RealRows`) with the interleaved float view of the data runs along
each axis, and one compiled pass of additions forms every output of both axes at once.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

from onboard_agent.dsp.kernels import mirror_rows_2d

LARGE_PRIME = 23  # from here on pocketfft's generic pass loses to two matrix products


def largest_prime_factor(n: int) -> int:
    best, p = 1, 2
    while p * p <= n:
        while n % p == 0:
            best, n = p, n // p
        p += 1
    return max(best, n) if n > 1 else best


def coprime_split(n: int) -> tuple[int, int] | None:
    """``(n1, n2)``, n1 <= n2, coprime, n1 n2 = n, smallest n1 + n2; None if there is none."""
    best = None
    for n1 in range(2, math.isqrt(n) + 1):
        if n % n1 == 0 and math.gcd(n1, n // n1) == 1:
            best = (n1, n // n1)
    return best


class RealRows:
    """The ``n`` distinct real rows of a length-``n`` DFT matrix, float32 (n, n).

    Rows ``0..half`` are ``cos(2 pi k j / n)``, rows ``half + k`` (k = 1..mirrored) are
    ``sin(2 pi k j / n)``; frequency ``k`` is ``C_k - j S_k`` and ``n - k`` is ``C_k + j S_k``.
    After :func:`~onboard_agent.dsp.kernels.mirror_rows_2d`, output row ``r`` holds frequency
    ``freqs[r]``: ``0..half`` in order, then ``n-1, n-2, ..., n-mirrored``.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.half = n // 2
        self.mirrored = (n - 1) // 2
        k, j = np.arange(self.half + 1)[:, None], np.arange(n)[None, :]
        angle = 2.0 * np.pi * k * j / n
        rows = np.concatenate([np.cos(angle), np.sin(angle[1 : self.mirrored + 1])])
        self.matrix = rows.astype(np.float32)
        self.freqs = np.concatenate(
            [np.arange(self.half + 1), n - np.arange(1, self.mirrored + 1)]
        )


class DopplerDft:
    """Unnormalised DFT over axis 0 of an (n, ...) complex64 array, result buffer reused.

    ``order[p]`` is the storage row of ring position ``p`` the input must use (the FIFO
    stores rows that way); ``bins[r]`` is the frequency index of output row ``r`` of
    ``spectrum``, the result buffer every call overwrites and returns.
    """

    def __init__(self, n: int, row_shape: tuple[int, ...]) -> None:
        self.n = n
        split = coprime_split(n) if largest_prime_factor(n) >= LARGE_PRIME else None
        self.split = split
        self.spectrum = np.empty((n, *row_shape), dtype=np.complex64)
        if split is None:
            self.order = np.arange(n)
            self.bins = np.arange(n)
            return
        n1, n2 = split
        p = np.arange(n)
        self.order = (p * pow(n2, -1, n1) % n1) * n2 + (p * pow(n1, -1, n2) % n2)
        self._first, self._second = RealRows(n1), RealRows(n2)
        r1, r2 = np.divmod(np.arange(n), n2)  # output row r = r1 n2 + r2
        k1, k2 = self._first.freqs[r1], self._second.freqs[r2]
        crt = (k1 * n2 * pow(n2, -1, n1) + k2 * n1 * pow(n1, -1, n2)) % n
        self.bins = crt
        self._mid = np.empty_like(self.spectrum)
        self._scratch = np.empty_like(self.spectrum)

    def __call__(self, data: np.ndarray) -> np.ndarray:
        """Spectrum rows (in ``bins`` order) of ``data`` (rows in ``order``); data is kept."""
        if self.split is None:
            np.copyto(self.spectrum, data)
            result = scipy.fft.fft(self.spectrum, axis=0, overwrite_x=True)
            if result is not self.spectrum:  # scipy may decline to work in place
                np.copyto(self.spectrum, result)
            return self.spectrum
        n1, n2 = self.split
        first, second = self._first, self._second
        z1 = self._scratch.view(np.float32).reshape(n1, -1)
        np.matmul(first.matrix, data.view(np.float32).reshape(n1, -1), out=z1)
        z2 = self._mid.view(np.float32).reshape(n1, n2, -1)
        np.matmul(second.matrix, z1.reshape(n1, n2, -1), out=z2)
        out = self.spectrum.view(np.float32).reshape(n1, n2, -1)
        mirror_rows_2d(z2, first.half, first.mirrored, second.half, second.mirrored, out)
        return self.spectrum
