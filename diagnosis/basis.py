"""Line-free cubic spline bases over an axis's travel.

A straightness shape, a thermal shape change g, a load shape h and an Abbe angular profile ε
are all defined modulo a straight line (ISO 230-1; DESIGN conventions): a line is invisible to
straightness runs (set-up line), and the line part of a *field* is squareness or a rigid
rotation, which the squareness effect carries. So every basis here spans cubic splines on
[lo, hi] with straight lines removed: its functions have zero least-squares line over a uniform
grid of the travel (:data:`LINE_GRID_POINTS`), which is the shape's reference line of ISO 230-1
for evenly weighted travel. Outside [lo, hi] values are held at the end (no extrapolation).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline

__all__ = ["LineFreeSpline", "LINE_GRID_POINTS"]

#: Uniform grid on which the reference line of a basis function is removed. The discrete LS line
#: on 401 points differs from the continuous one by O(1/N^2) ~ 1e-5 of the shape: negligible.
LINE_GRID_POINTS = 401
#: 2-point Gauss-Legendre nodes on [0, 1]: exact for the penalty integrand B_j'' B_k'' (quadratic).
_GL2_U = np.array([0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)])


class LineFreeSpline:
    """Cubic B-spline basis on breakpoints ``breaks_mm`` minus each function's LS line.

    Parameters
    ----------
    breaks_mm : (m+1,) strictly increasing breakpoints, mm (the ends are the basis's domain).

    Attributes
    ----------
    k : number of basis functions (m + 3 B-splines, minus 2 for the removed line).
    """

    def __init__(self, breaks_mm):
        b = np.asarray(breaks_mm, dtype=float)
        if b.ndim != 1 or b.size < 2 or np.any(np.diff(b) <= 0):
            raise ValueError("breaks_mm must be strictly increasing with >= 2 entries")
        self.breaks_mm = b
        self.lo, self.hi = float(b[0]), float(b[-1])
        span = self.hi - self.lo
        self._span = span
        br = (b - self.lo) / span
        self.t = np.concatenate([[0.0] * 3, br, [1.0] * 3])
        K = self.t.size - 4
        # coefficient-space basis orthogonal to lines: B-spline coefficients of a line are
        # (c0 + c1 * Greville abscissae); T maps reduced coefficients -> full coefficients
        xi = (self.t[1:-3] + self.t[2:-2] + self.t[3:-1]) / 3.0
        Q, _ = np.linalg.qr(np.column_stack([np.ones(K), xi]), mode="complete")
        T = Q[:, 2:]
        # remove the LS line over a uniform grid from every reduced function
        g = np.linspace(0.0, 1.0, LINE_GRID_POINTS)
        Bg = BSpline.design_matrix(g, self.t, 3).toarray() @ T
        L = np.column_stack([np.ones_like(g), g])
        self._line = np.linalg.lstsq(L, Bg, rcond=None)[0]  # (2, k): line of each function
        self.T = T
        self.k = T.shape[1]
        # roughness penalty int f''(u)^2 du of the reduced coefficients (lines have none)
        h = np.diff(br)
        uq = (br[:-1, None] + h[:, None] * _GL2_U[None, :]).ravel()
        wq = np.repeat(h / 2.0, 2)
        D2 = BSpline(self.t, np.eye(K), 3)(uq, nu=2) @ T
        self.penalty = (D2 * wq[:, None]).T @ D2

    @classmethod
    def uniform(cls, lo_mm: float, hi_mm: float, n_segments: int) -> "LineFreeSpline":
        """Basis with ``n_segments`` equal segments over [lo_mm, hi_mm]."""
        return cls(np.linspace(lo_mm, hi_mm, int(n_segments) + 1))

    def u(self, p_mm) -> np.ndarray:
        return np.clip((np.asarray(p_mm, dtype=float) - self.lo) / self._span, 0.0, 1.0)

    def design(self, p_mm) -> np.ndarray:
        """(n, k) basis values at positions p_mm (n,)."""
        u = self.u(p_mm)
        B = BSpline.design_matrix(u, self.t, 3).toarray() @ self.T
        return B - self._line[0] - np.outer(u, self._line[1])

    def evaluate(self, coef, p_mm) -> np.ndarray:
        """Function with reduced coefficients ``coef`` (k,) at p_mm (any shape)."""
        p = np.asarray(p_mm, dtype=float)
        return (self.design(p.ravel()) @ np.asarray(coef, dtype=float)).reshape(p.shape)

    def to_piecewise(self, coef):
        """The function with reduced coefficients ``coef`` (k,) as a :class:`fitting.PiecewisePoly`
        on [lo, hi] (um of mm), exact: the B-spline part converted piece by piece, its removed
        line subtracted. Outside [lo, hi] PiecewisePoly holds the end values, as :meth:`design`."""
        from fitting import PiecewisePoly

        c = np.asarray(coef, dtype=float)
        full = self.T @ c
        spl = BSpline(self.lo + self.t * self._span, full, 3)
        a_u, b_u = self._line @ c  # line a_u + b_u * u, u = (p - lo) / span
        b = b_u / self._span
        return PiecewisePoly.from_bspline(spl).minus_line(a_u - b * self.lo, b)

    def grid(self, n: int = LINE_GRID_POINTS) -> np.ndarray:
        return np.linspace(self.lo, self.hi, n)

    def to_dict(self) -> dict:
        return {"breaks_mm": self.breaks_mm.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "LineFreeSpline":
        return cls(np.asarray(d["breaks_mm"], dtype=float))
