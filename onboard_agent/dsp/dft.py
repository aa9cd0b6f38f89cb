"""The doppler DFT over the FIFO's rows: prime-factor matrix products or an FFT.

pocketfft (scipy.fft) handles a transform length with a large prime factor (e.g. 185 =
5 x 37) with a slow generic pass. For ``N = N1 N2`` with coprime factors the Good-Thomas
mapping turns the length-N DFT into a 2-D ``N1 x N2`` DFT without twiddle factors, i.e. two
small matrix products, when the input rows are stored in the Ruritanian order (ring position
``p`` at slot ``(p / N2 mod N1) N2 + (p / N1 mod N2)``, inverses mod N1 / N2) and the output
row ``k1 N2 + k2`` is the frequency ``k`` with ``k = k1 mod N1``, ``k = k2 mod N2`` (CRT). The
FIFO stores its rows in that order, so no gather is needed. Other lengths use the FFT.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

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


def _dft_matrix(n: int) -> np.ndarray:
    k = np.arange(n)
    return np.exp(-2j * np.pi * np.outer(k, k) / n).astype(np.complex64)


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
        k1, k2 = np.divmod(np.arange(n), n2)  # output row r = k1 n2 + k2
        crt = (k1 * n2 * pow(n2, -1, n1) + k2 * n1 * pow(n1, -1, n2)) % n
        self.bins = crt
        self._f1, self._f2 = _dft_matrix(n1), _dft_matrix(n2)
        self._mid = np.empty_like(self.spectrum)

    def __call__(self, data: np.ndarray) -> np.ndarray:
        """Spectrum rows (in ``bins`` order) of ``data`` (rows in ``order``); data is kept."""
        if self.split is None:
            np.copyto(self.spectrum, data)
            result = scipy.fft.fft(self.spectrum, axis=0, overwrite_x=True)
            if result is not self.spectrum:  # scipy may decline to work in place
                np.copyto(self.spectrum, result)
            return self.spectrum
        n1, n2 = self.split
        np.matmul(self._f1, data.reshape(n1, -1), out=self._mid.reshape(n1, -1))
        np.matmul(self._f2, self._mid.reshape(n1, n2, -1), out=self.spectrum.reshape(n1, n2, -1))
        return self.spectrum
