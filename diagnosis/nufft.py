"""Sums of complex exponentials at unevenly spaced points over an evenly spaced frequency grid.

``G[j, v] = sum_r c[r, v] exp(2πi p_r (f0 + j df))``, j < F: the periodogram's sums (Lomb-Scargle
on unevenly spaced targets) for many weight vectors at once. Directly this is O(r F) per vector,
and on dense data both grow with the points (F spans the frequencies down to a few target
spacings): 6 000 rows of a component x 3 000 frequencies x 60 shape columns took 2.4 s per
component. Here it is a non-uniform FFT of type 1 by Gaussian gridding (Dutt & Rokhlin 1993;
Greengard & Lee 2004, "Accelerating the nonuniform fast Fourier transform", SIAM Rev. 46: 443):
each point's weight is spread onto an oversampled regular grid by a Gaussian, the grid is
transformed by an FFT, and the Gaussian's transform is divided out. O(r W + F log F) per vector
(W the spreading width); with oversampling 2 and 12 grid points spread each side the relative
error is ~1e-12 of ``sum_r |c_r|`` (Greengard & Lee, Table 1), which the tests bound.
"""

from __future__ import annotations

import numpy as np
import scipy.fft
import scipy.sparse

#: Oversampling of the regular grid (Greengard & Lee's R).
OVERSAMPLING = 2
#: Grid points spread each side of a point (Greengard & Lee's M_sp): 12 for ~12 digits at R = 2.
SPREAD = 12
#: Below this many frequencies the sums are formed directly (O(r F), no grid to set up).
DIRECT_MAX_FREQUENCIES = 4 * SPREAD


class GridSums:
    """``G = sums(c)``: (F,) or (F, v) complex sums ``sum_r c_r exp(2πi p_r f_j)``, ``f_j = f0 +
    j df``, for weights ``c`` (r,) or (r, v) real or complex at the points ``p_mm`` (r,), mm;
    ``f0``, ``df`` in 1/mm. The spreading is set up once per (points, grid) and serves any number
    of weight vectors."""

    def __init__(self, p_mm: np.ndarray, f0: float, df: float, F: int):
        p = np.asarray(p_mm, dtype=float)
        self.F = int(F)
        if self.F < 1:
            raise ValueError("GridSums needs at least one frequency")
        self.r = p.size
        self._direct = self.F <= DIRECT_MAX_FREQUENCIES
        if self._direct:  # formed at each call: kept, (r, F) would outweigh the grid's set-up
            self._p, self._f = p, f0 + df * np.arange(self.F)
            return
        j0 = self.F // 2  # the grid's frequencies k = j - j0 are centred on 0
        # exp(2πi p f_j) = exp(2πi p (f0 + j0 df)) exp(i x k), x = 2π (p df mod 1)
        self._phase = np.exp(2j * np.pi * p * (f0 + j0 * df))
        x = 2.0 * np.pi * np.mod(p * df, 1.0)
        M = 2 * ((max(self.F, 2 * SPREAD) + 1) // 2)  # even, at least F
        Mr = scipy.fft.next_fast_len(OVERSAMPLING * M)
        R = Mr / M
        self._tau = np.pi * SPREAD / (M**2 * R * (R - 0.5))  # Greengard & Lee (9)
        h = 2.0 * np.pi / Mr
        m = np.floor(x / h).astype(np.int64)[:, None] + np.arange(-SPREAD + 1, SPREAD + 1)  # (r, 2 SPREAD)
        g = np.exp(-((x[:, None] - m * h) ** 2) / (4.0 * self._tau))
        rows = np.broadcast_to(np.arange(self.r)[:, None], m.shape)
        # duplicates (a grid shorter than the spread) add up: the periodised Gaussian
        self._spread = scipy.sparse.csr_matrix((g.ravel(), (np.mod(m, Mr).ravel(), rows.ravel())), shape=(Mr, self.r))
        k = np.arange(self.F) - j0
        self._take = np.mod(k, Mr)
        self._deconvolve = np.sqrt(np.pi / self._tau) * np.exp(k.astype(float) ** 2 * self._tau)

    def __call__(self, c: np.ndarray) -> np.ndarray:
        c = np.asarray(c)
        one = c.ndim == 1
        c2 = c[:, None] if one else c
        if c2.shape[0] != self.r:
            raise ValueError(f"GridSums: {c2.shape[0]} weights for {self.r} points")
        if self._direct:
            out = np.exp(2j * np.pi * np.outer(self._f, self._p)) @ c2
        else:
            grid = self._spread @ (c2 * self._phase[:, None])  # (Mr, v)
            out = scipy.fft.ifft(grid, axis=0)[self._take] * self._deconvolve[:, None]
        return out[:, 0] if one else out
