"""Piecewise polynomial shapes with fast vectorised evaluation.

Every component fit in :mod:`fitting` is stored as a :class:`PiecewisePoly`: breakpoints
``breaks_mm`` (m+1,) strictly increasing, and per-piece coefficients ``coef`` (m, k+1) of a
polynomial of degree k in the *normalised local* variable ``u = (p - breaks[i]) / h_i`` in [0, 1],
highest power first (the same layout as :class:`scipy.interpolate.PPoly` but row-major and in the
normalised variable, so that coefficients are all in um and well scaled for any piece length).

Evaluation uses ``np.searchsorted`` + Horner on the precomputed coefficients (no scipy object
per call), so it reaches tens of millions of evaluations per second.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, PPoly

__all__ = ["PiecewisePoly"]

#: Cap on the lookup-table size (ints); 65 536 cells = 0.5 MB, cache-resident.
_MAX_CELLS = 1 << 16
#: Evaluation chunk (points): ~10 temporaries of 32k doubles stay in a 2-3 MB L2/L3 cache.
_CHUNK = 1 << 15


class PiecewisePoly:
    """Piecewise polynomial f(p) in um of a position p in mm, defined on [breaks[0], breaks[-1]].

    Parameters
    ----------
    breaks_mm : (m+1,) array_like
        Strictly increasing breakpoints, mm.
    coef_um : (m, k+1) array_like
        Coefficients of piece i in ``u = (p - breaks[i]) / (breaks[i+1] - breaks[i])``,
        highest power first, um.
    """

    __slots__ = ("breaks_mm", "coef_um", "_inv_h", "_cT", "_table", "_cell_inv", "_extra")

    def __init__(self, breaks_mm, coef_um):
        b = np.ascontiguousarray(breaks_mm, dtype=float)
        c = np.ascontiguousarray(coef_um, dtype=float)
        if b.ndim != 1 or b.size < 2:
            raise ValueError(f"breaks_mm must be 1-D with >= 2 entries, got shape {b.shape}")
        if c.ndim != 2 or c.shape[0] != b.size - 1:
            raise ValueError(f"coef_um must have shape ({b.size - 1}, k+1), got {c.shape}")
        if not np.all(np.diff(b) > 0):
            raise ValueError("breaks_mm must be strictly increasing")
        if not (np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
            raise ValueError("breaks_mm and coef_um must be finite")
        self.breaks_mm = b
        self.coef_um = c
        self._inv_h = 1.0 / np.diff(b)
        self._cT = np.ascontiguousarray(c.T)  # (k+1, m): one contiguous row per power for np.take
        self._build_lookup()

    def _build_lookup(self):
        """Uniform-cell lookup table replacing a binary search per point.

        Cell j of width L / n_cells maps to the piece containing its left end; a point in cell j
        lies in piece table[j] + s with 0 <= s <= table[j+1] - table[j], resolved by ``_extra``
        vectorised compare-and-step passes (usually 1: cells are at most as wide as the
        shortest piece, up to ``_MAX_CELLS``).
        """
        b = self.breaks_mm
        L = b[-1] - b[0]
        m = b.size - 1
        n_cells = int(min(max(np.ceil(L / np.diff(b).min()) + 1, m, 1), _MAX_CELLS))
        self._cell_inv = n_cells / L
        edges = b[0] + np.arange(n_cells + 1) / self._cell_inv
        tab = np.clip(np.searchsorted(b, edges, side="right") - 1, 0, m - 1)
        self._extra = int(np.max(np.diff(tab))) if n_cells > 0 else 0
        self._table = tab.astype(np.intp)

    def piece_index(self, pc: np.ndarray) -> np.ndarray:
        """Piece index (n,) of positions already clipped to the domain."""
        b = self.breaks_mm
        j = ((pc - b[0]) * self._cell_inv).astype(np.intp)
        np.clip(j, 0, self._table.size - 2, out=j)
        i = np.take(self._table, j)
        i -= np.take(b, i) > pc  # float rounding of the cell index at a cell edge
        if self._extra:
            nb = b[1:].copy()
            nb[-1] = np.inf  # the last piece is closed at the right end
            for _ in range(self._extra):
                i += np.take(nb, i) <= pc
        return i

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_ppoly(cls, pp: PPoly) -> "PiecewisePoly":
        """Convert a scipy PPoly (coefficients in ``(x - x_i)``, shape (k+1, m)), dropping
        zero-length pieces (repeated knots of a clamped spline)."""
        x = np.asarray(pp.x, dtype=float)
        c = np.asarray(pp.c, dtype=float)
        h = np.diff(x)
        keep = h > 0
        x_keep = np.concatenate([x[:-1][keep], x[1:][keep][-1:]])
        c = c[:, keep]
        h = h[keep]
        k = c.shape[0] - 1
        powers = np.arange(k, -1, -1)[:, None]  # highest first
        cu = (c * h[None, :] ** powers).T  # coefficient of u^j = c_j h^j
        return cls(x_keep, cu)

    @classmethod
    def from_bspline(cls, spl: BSpline) -> "PiecewisePoly":
        """Exact conversion of a scipy BSpline on its base interval ``[t[k], t[-k-1]]``."""
        k = spl.k
        t = spl.t
        lo, hi = t[k], t[-k - 1]
        pp = PPoly.from_spline(spl)
        inner = (pp.x[:-1] >= lo) & (pp.x[1:] <= hi)
        x = np.concatenate([pp.x[:-1][inner], [hi]])
        c = pp.c[:, inner]
        return cls.from_ppoly(PPoly(c, x, extrapolate=False))

    @classmethod
    def linear_interpolant(cls, x_mm, y_um) -> "PiecewisePoly":
        """Piecewise-linear interpolant through (x_mm, y_um); x strictly increasing, >= 2 points."""
        x = np.asarray(x_mm, dtype=float)
        y = np.asarray(y_um, dtype=float)
        return cls(x, np.column_stack([np.diff(y), y[:-1]]))

    # ------------------------------------------------------------------ properties
    @property
    def degree(self) -> int:
        return self.coef_um.shape[1] - 1

    @property
    def domain_mm(self) -> tuple[float, float]:
        return float(self.breaks_mm[0]), float(self.breaks_mm[-1])

    # ------------------------------------------------------------------ evaluation
    def __call__(self, p_mm, nu: int = 0) -> np.ndarray:
        """Evaluate f (nu=0) or its nu-th derivative (um/mm^nu) at p_mm (any shape).

        Points outside the domain take the end piece's value at the end point (hold); callers
        that must refuse out-of-travel points check the domain themselves.
        """
        p = np.asarray(p_mm, dtype=float)
        shape = p.shape
        p = p.ravel()
        if p.size <= _CHUNK:
            return self._eval(p, nu).reshape(shape)
        out = np.empty(p.size)
        for s in range(0, p.size, _CHUNK):  # chunks stay cache-resident across the passes
            out[s:s + _CHUNK] = self._eval(p[s:s + _CHUNK], nu)
        return out.reshape(shape)

    def _eval(self, p: np.ndarray, nu: int) -> np.ndarray:
        b = self.breaks_mm
        pc = np.clip(p, b[0], b[-1])
        i = self.piece_index(pc)
        u = (pc - np.take(b, i)) * np.take(self._inv_h, i)
        cT = self._cT
        for _ in range(nu):  # differentiate in u: d/du sum c_j u^j
            if cT.shape[0] == 1:
                return np.zeros(p.size)
            cT = (cT * np.arange(cT.shape[0] - 1, -1, -1)[:, None])[:-1]
        out = np.take(cT[0], i)  # Horner on gathered coefficients
        for j in range(1, cT.shape[0]):
            out *= u
            out += np.take(cT[j], i)
        if nu:
            out *= np.take(self._inv_h, i) ** nu  # du/dp = 1/h
            out[(p < b[0]) | (p > b[-1])] = 0.0  # held value has zero derivative
        return out

    # ------------------------------------------------------------------ algebra
    def minus_line(self, a_um: float, b_um_per_mm: float) -> "PiecewisePoly":
        """Return f(p) - (a + b p) exactly (a in um, b in um/mm)."""
        c = self.coef_um.copy()
        x0 = self.breaks_mm[:-1]
        h = np.diff(self.breaks_mm)
        # a + b p = (a + b x0) + (b h) u
        c[:, -1] -= a_um + b_um_per_mm * x0
        if c.shape[1] >= 2:
            c[:, -2] -= b_um_per_mm * h
        else:  # degree 0: promote to degree 1
            c = np.column_stack([-b_um_per_mm * h, c[:, -1]])
        return PiecewisePoly(self.breaks_mm, c)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        return {"breaks_mm": self.breaks_mm.tolist(), "coef_um": self.coef_um.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "PiecewisePoly":
        return cls(np.asarray(d["breaks_mm"], dtype=float), np.asarray(d["coef_um"], dtype=float))

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, PiecewisePoly)
            and np.array_equal(self.breaks_mm, other.breaks_mm)
            and np.array_equal(self.coef_um, other.coef_um)
        )

    def __repr__(self) -> str:
        lo, hi = self.domain_mm
        return f"PiecewisePoly(degree={self.degree}, pieces={self.coef_um.shape[0]}, domain=[{lo:g}, {hi:g}] mm)"
