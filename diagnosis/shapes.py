"""The straightness-only part of the joint model: one penalised line-free spline per component.

Knots at the component's distinct straightness targets (one per target up to
:data:`MAX_SEGMENTS` segments, then quantiles), the same rule as ``fitting``'s ``lsq`` method;
the smoothing parameter of each component by GCV on its own straightness runs (Craven & Wahba
1979), in the Demmler-Reinsch basis so that every lam costs O(K) (Demmler & Reinsch 1975).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .basis import LineFreeSpline
from .data import AXES, COMPONENTS, Measurements

__all__ = ["ShapeBlock", "build_shapes", "DemmlerReinsch", "MAX_SEGMENTS", "TARGET_TOL_MM"]

#: Upper bound on spline segments per component; beyond it the penalty, not the knot count, sets
#: the resolution (Ruppert 2002). 60 resolves features of ~2 % of the travel (the plans' finest
#: target spacing) and keeps the joint normal matrix near 360 x 360 for six components.
MAX_SEGMENTS = 60
#: Commanded positions closer than this are one target, mm (as fitting.TARGET_TOL_MM).
TARGET_TOL_MM = 0.01
#: log10 span of the GCV search grid around the largest eigenvalue (16 decades, 10 per decade).
_GCV_DECADES = (-12.0, 4.0)
_GCV_GRID = 161


def distinct_positions(p_mm: np.ndarray, tol_mm: float = TARGET_TOL_MM) -> np.ndarray:
    """Sorted distinct positions (chains closer than tol_mm merged to their mean)."""
    ps = np.sort(p_mm)
    new = np.concatenate([[True], np.diff(ps) > tol_mm])
    g = np.cumsum(new) - 1
    return np.bincount(g, weights=ps) / np.bincount(g)


class DemmlerReinsch:
    """Penalised fit ``min ||y - B c||^2 + lam c' Omega c`` in its eigen-basis.

    Parameters: Bp (m, k) projected basis, yp (m,), omega (k, k) positive definite, n_eff
    (m minus nuisance parameters). ``Atil`` (m, r) orthonormal, ``mu`` (r,) so that the smoother
    is ``S_lam = Atil diag(mu / (mu + lam)) Atil'``.
    """

    def __init__(self, Bp: np.ndarray, yp: np.ndarray, omega: np.ndarray, n_eff: int):
        e, E = np.linalg.eigh(omega)
        e = np.maximum(e, e.max() * 1e-14)
        W = E / np.sqrt(e)
        A = Bp @ W
        mu, V = np.linalg.eigh(A.T @ A)
        keep = mu > mu.max() * 1e-12
        self.mu = mu[keep]
        self.Atil = (A @ V[:, keep]) / np.sqrt(self.mu)
        self.n_eff = int(n_eff)
        self.set_y(yp)

    def set_y(self, yp: np.ndarray) -> None:
        self.ay = self.Atil.T @ yp
        self.yy = float(yp @ yp)

    def rss(self, lam):
        lam = np.asarray(lam, float)[..., None]
        # ||(I - S) y||^2 = y'y - sum ay^2 (2w - w^2), w = mu / (mu + lam)
        r = self.yy - np.sum(self.ay**2 * self.mu * (self.mu + 2 * lam) / (self.mu + lam) ** 2, axis=-1)
        return np.maximum(r, 0.0)

    def edf(self, lam):
        lam = np.asarray(lam, float)[..., None]
        return np.sum(self.mu / (self.mu + lam), axis=-1)

    def lam_grid(self) -> np.ndarray:
        top = np.log10(self.mu.max())
        return 10.0 ** np.linspace(top + _GCV_DECADES[0], top + _GCV_DECADES[1], _GCV_GRID)

    def gcv_choose(self) -> float:
        lam = self.lam_grid()
        dof = self.n_eff - self.edf(lam)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(dof > 0.5, self.n_eff * self.rss(lam) / dof**2, np.inf)
        return float(lam[int(np.argmin(g))])


@dataclass
class ShapeBlock:
    """Component ``comp``: basis, its columns in the joint design, penalty and smoothing."""

    comp: str
    spline: LineFreeSpline
    cols: slice
    omega: np.ndarray
    lam: float
    rows: np.ndarray  # (n,) bool straightness rows of the component
    n_targets: int
    dr: DemmlerReinsch


def build_shapes(meas: Measurements, yp: np.ndarray):
    """Shape blocks of every component that has straightness rows.

    Returns ``(blocks, X_raw (n, p_s))``: X_raw holds ``u_Q * b_j(p)`` on every row.
    """
    blocks, cols = [], []
    start = 0
    for c in COMPONENTS:
        rows = meas.component_rows(c)
        if not np.any(rows):
            continue
        ip, iq = AXES.index(c[0]), AXES.index(c[1])
        targets = distinct_positions(meas.pos_mm[rows, ip])
        if targets.size < 4:
            raise ValueError(f"diagnose: component {c} has {targets.size} distinct positions; at least 4 are needed")
        if targets.size - 1 <= MAX_SEGMENTS:
            br = targets
        else:
            br = np.quantile(targets, np.linspace(0.0, 1.0, MAX_SEGMENTS + 1))
        spline = LineFreeSpline(br)
        X = np.zeros((meas.n, spline.k))
        vis = meas.u[:, iq] != 0.0
        X[vis] = spline.design(meas.pos_mm[vis, ip]) * meas.u[vis, iq][:, None]
        Bp = meas.project(X)[rows]
        n_eff = int(rows.sum()) - int(np.sum(meas.nuisance_per_run[np.unique(meas.run[rows])]))
        dr = DemmlerReinsch(Bp, yp[rows], spline.penalty, n_eff)
        lam = dr.gcv_choose()
        blocks.append(ShapeBlock(c, spline, slice(start, start + spline.k), spline.penalty, lam, rows,
                                 targets.size, dr))
        cols.append(X)
        start += spline.k
    if not blocks:
        raise ValueError("diagnose: no straightness rows; the straightness model needs them")
    return blocks, np.hstack(cols)


def penalty_matrix(blocks, p_total: int, lam_override: dict | None = None) -> np.ndarray:
    """(p_total, p_total) block-diagonal lam_c * Omega_c (zeros for effect columns)."""
    P = np.zeros((p_total, p_total))
    for b in blocks:
        lam = (lam_override or {}).get(b.comp, b.lam)
        P[b.cols, b.cols] = lam * b.omega
    return P
