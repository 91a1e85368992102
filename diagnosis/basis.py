"""Line-free cubic spline bases over an axis's travel.

A straightness shape, a thermal shape change g, a load shape h and an Abbe angular profile ε
are all defined modulo a straight line (ISO 230-1; DESIGN conventions): a line is invisible to
straightness runs (set-up line), and the line part of a *field* is squareness or a rigid
rotation, which the squareness effect carries. So every basis here spans cubic splines on
[lo, hi] with straight lines removed: its functions have zero *continuous* least-squares line
over [lo, hi] (the shape's reference line of ISO 230-1 for evenly weighted travel; the
simulator's and the foreign tool's truths use the same), integrated exactly by Gauss-Legendre
quadrature per segment. Outside [lo, hi] values are held at the end (no extrapolation).

Models registered before this convention took the line over a uniform grid of
:data:`LINE_GRID_POINTS` points (ends included). That sum weights the two ends as fully as any
interior point, so its mean and slope differ from the continuous ones by O(1/N) of the shape's
end values (0.25 % at N = 401), not O(1/N^2): an Abbe profile of 24 urad on a 1.5 m axis came
out with a spurious tilt of 0.11 urad/m and level of -0.03 urad, and with the 13.5 m lever of
the other axis that tilt showed as a 0.76 urad squareness. Such models rebuild with their grid
(:meth:`LineFreeSpline.from_dict`), so their predictions do not change.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline

__all__ = ["LineFreeSpline", "LINE_GRID_POINTS", "continuous_line"]

#: The legacy reference line (models registered before the continuous one): an LS line over a
#: uniform grid of this many points, ends included (module docstring).
LINE_GRID_POINTS = 401
#: 2-point Gauss-Legendre nodes on [0, 1]: exact for the penalty integrand B_j'' B_k'' (quadratic).
_GL2_U = np.array([0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)])
#: 3-point Gauss-Legendre nodes and weights on [0, 1]: exact to degree 5, so for the moments
#: int B(u) du and int u B(u) du of a cubic piece (degree 4).
_GL3_U = 0.5 + 0.5 * np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL3_W = np.array([5.0, 8.0, 5.0]) / 18.0


def continuous_line(values_at, breaks_u) -> np.ndarray:
    """(2, k) continuous least-squares line ``a + b u`` over u in [0, 1] of k functions that are
    polynomials of degree <= 4 between the breakpoints ``breaks_u`` (m+1,) (cubic splines, or
    cubic splines times a line).

    ``values_at(u)`` (q,) -> (q, k). Normal equations of min int (f - a - b u)^2 du:
    [[1, 1/2], [1/2, 1/3]] [a, b] = [int f, int u f], the moments by 3-point Gauss-Legendre per
    segment (exact)."""
    br = np.asarray(breaks_u, dtype=float)
    h = np.diff(br)
    uq = (br[:-1, None] + h[:, None] * _GL3_U[None, :]).ravel()
    wq = (h[:, None] * _GL3_W[None, :]).ravel()
    F = values_at(uq)  # (q, k)
    m0, m1 = wq @ F, (wq * uq) @ F
    N = np.array([[1.0, 0.5], [0.5, 1.0 / 3.0]])
    return np.linalg.solve(N, np.vstack([m0, m1]))


class LineFreeSpline:
    """Cubic B-spline basis on breakpoints ``breaks_mm`` minus each function's LS line.

    Parameters
    ----------
    breaks_mm : (m+1,) strictly increasing breakpoints, mm (the ends are the basis's domain).
    line_grid_points : None (default) removes each function's continuous LS line over the
        domain; an int, the legacy line over a uniform grid of that many points (models
        registered before, module docstring).

    Attributes
    ----------
    k : number of basis functions (m + 3 B-splines, minus 2 for the removed line).
    """

    def __init__(self, breaks_mm, line_grid_points: int | None = None):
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
        # remove the LS line from every reduced function: (2, k) line of each function
        self.line_grid_points = None if line_grid_points is None else int(line_grid_points)
        if self.line_grid_points is None:
            self._line = continuous_line(lambda u: BSpline.design_matrix(u, self.t, 3).toarray() @ T, br)
        else:
            g = np.linspace(0.0, 1.0, self.line_grid_points)
            Bg = BSpline.design_matrix(g, self.t, 3).toarray() @ T
            self._line = np.linalg.lstsq(np.column_stack([np.ones_like(g), g]), Bg, rcond=None)[0]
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
        line = "continuous" if self.line_grid_points is None else f"grid{self.line_grid_points}"
        return {"breaks_mm": self.breaks_mm.tolist(), "line": line}

    @classmethod
    def from_dict(cls, d: dict) -> "LineFreeSpline":
        """Rebuild; a dict without ``line`` is from a model registered before the continuous
        line and keeps its grid line (module docstring)."""
        line = d.get("line", f"grid{LINE_GRID_POINTS}")
        grid = None if line == "continuous" else int(line.removeprefix("grid"))
        return cls(np.asarray(d["breaks_mm"], dtype=float), line_grid_points=grid)
