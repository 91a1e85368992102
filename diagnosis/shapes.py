"""The straightness-only part of the joint model: one penalised line-free spline per component.

Knots at the component's distinct straightness targets (one per target up to
:data:`MAX_SEGMENTS` segments, then quantiles), the same rule as ``fitting``'s ``lsq`` method,
plus a knot between two targets where the diagonals see form the targets leave unknown
(:func:`_unresolved_midpoints`);
the smoothing parameter of each component by GCV on its own straightness runs (Craven & Wahba
1979), in the Demmler-Reinsch basis so that every lam costs O(K) (Demmler & Reinsch 1975).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fitting.component import cluster_positions
from fitting.component import within_group_variance
from fitting.machine import MIN_OWN_NOISE_DOF, pool_own_noise  # the same rule as fitting's lsq

from .basis import LineFreeSpline
from .data import AXES, COMPONENTS, Measurements, diagonal_rows

__all__ = ["ShapeBlock", "build_shapes", "DemmlerReinsch", "MAX_SEGMENTS", "TARGET_TOL_MM", "targets_of_one_run"]

#: Upper bound on spline segments per component; beyond it the penalty, not the knot count, sets
#: the resolution (Ruppert 2002). 60 resolves features of ~2 % of the travel (the plans' finest
#: target spacing) and keeps the joint normal matrix near 360 x 360 for six components.
MAX_SEGMENTS = 60
#: Commanded positions closer than this are one target, mm (as fitting.TARGET_TOL_MM).
TARGET_TOL_MM = 0.01
#: log10 span of the GCV search grid around the largest eigenvalue (16 decades, 10 per decade).
_GCV_DECADES = (-12.0, 4.0)
_GCV_GRID = 161
#: A knot is added between two targets where the shape's posterior sd there, under the
#: straightness runs' roughness prior, exceeds this many noise sds (:func:`_unresolved_midpoints`).
#: On the other tool's campaigns with 6-13 targets per axis the components whose form the
#: diagonals showed between targets had 3-35; a periodic error of 3-4 spacings left out of the
#: model makes its own component's prior rough enough for 1.0-2.3 on 22 targets (with 1, the knots
#: there let the shape follow the sinusoid between the targets: 2 of that tool's 20 periodic
#: errors lost). 3 sds is also where a single reading stands out of the noise.
MIDPOINT_POSTERIOR_SD_NOISE = 3.0
#: The same where the component has fewer targets than the periodic search needs
#: (:data:`diagnosis.effects.periodic.MIN_TARGETS_PER_PASS`): no periodic error can be tested
#: there, so a knot costs nothing, and one reading's sd is the bound. On the other tool's
#: campaigns with waves of up to 4 cycles on 6-13 targets, 3 left false positioning terms on 1 of
#: 12 machines (4.3 um of volumetric error, 1.9 without them); 1 finds the right effects on all 12.
MIDPOINT_POSTERIOR_SD_NOISE_SPARSE = 1.0


def distinct_positions(p_mm: np.ndarray, run: np.ndarray | None = None, tol_mm: float = TARGET_TOL_MM) -> np.ndarray:
    """Sorted distinct positions of ``p_mm`` (n,) of runs ``run`` (n,): the targets as the fits
    group them (:func:`fitting.component.cluster_positions`: chains closer than ``tol_mm``, than
    0.01 % of their span or than one run's scatter about its targets, merged to their mean)."""
    return cluster_positions(np.asarray(p_mm, dtype=float), tol_mm, run)[1]


def targets_of_one_run(meas: Measurements, rows: np.ndarray, ip: int) -> int:
    """The most distinct positions of axis ``ip`` that one run takes on ``rows`` (n,) bool: the
    target count that sets how finely an effect's shape seen on those rows may be resolved
    (:func:`diagnosis.effects.base.shape_candidate`), 0 where no row is selected.

    Runs that share their targets (a component's straightness runs) give the targets' count.
    Runs that each sample at positions of their own (diagonals of different lengths, foreign
    plans) do not resolve a shape finer than one run does: every run brings its own set-up
    nuisance, so a spline with knots closer than one run's spacing can give each run's
    interleaved points a pattern of their own. On the other tool's campaign of seed 38
    (tests/foreign_fuzz.py: three body diagonals of 19-23 targets over a 217 mm Z axis, 59
    positions pooled) a 32-segment Z positioning shape did so: 510 +- 162 um at 2.7 mm, its sd
    between the positions 16x that at them (1.0-1.7x at 2-16 segments), for an Abbe error the
    runs could not test."""
    idx = np.flatnonzero(rows)
    if not idx.size:
        return 0
    run = meas.run[idx]
    p = meas.pos_mm[idx, ip]
    return max(distinct_positions(p[run == r], run[run == r]).size for r in np.unique(run))


class DemmlerReinsch:
    """Penalised fit ``min ||y - B c||^2 + lam c' Omega c`` in its eigen-basis.

    Parameters: Bp (m, k) projected basis, yp (m,), omega (k, k) positive definite, n_eff
    (m minus nuisance parameters), n_positions: the distinct positions of the m rows, if known.
    ``Atil`` (m, r) orthonormal, ``mu`` (r,) so that the smoother is
    ``S_lam = Atil diag(mu / (mu + lam)) Atil'``.

    Rows at G distinct positions, each run's line taken off, determine at most G - 2 of the k
    line-free directions: the k - G + 2 others have mu = 0 exactly, in floating point a roundoff
    of up to 6e-12 of the largest (the random sweep's seed 25, tests/foreign_fuzz.py), above
    the relative floor of 1e-12, which then drew GCV to its lowest lam. Given ``n_positions``
    they are dropped by count, the lowest of the ascending mu.
    """

    def __init__(self, Bp: np.ndarray, yp: np.ndarray, omega: np.ndarray, n_eff: int,
                 n_positions: int | None = None):
        e, E = np.linalg.eigh(omega)
        e = np.maximum(e, e.max() * 1e-14)
        W = E / np.sqrt(e)
        A = Bp @ W
        mu, V = np.linalg.eigh(A.T @ A)
        keep = mu > mu.max() * 1e-12
        if n_positions is not None:
            keep[: max(mu.size - (int(n_positions) - 2), 0)] = False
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

    def choose(self, known_sigma2: float | None = None) -> float:
        """GCV's smoothing, or with the noise variance ``known_sigma2`` (in the rows' units)
        known, UBRE's (Mallows' C_p: RSS + 2 sigma^2 tr S), as fitting's ``lsq``
        (:func:`fitting.machine._machine_noise_um`)."""
        if known_sigma2 is None:
            return self.gcv_choose()
        lam = self.lam_grid()
        return float(lam[int(np.argmin(self.rss(lam) + 2.0 * known_sigma2 * self.edf(lam)))])

    def own_noise(self, lam: float) -> tuple[float, float]:
        """``(sigma^2, dof)`` of the residual at ``lam``: RSS / (n_eff - tr S)."""
        dof = float(self.n_eff - self.edf(lam))
        return (float(self.rss(lam)) / dof if dof > 0 else float("nan")), dof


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
    #: the most distinct positions one straightness run takes (:func:`targets_of_one_run`)
    n_run_targets: int
    dr: DemmlerReinsch
    #: (lo, hi) mm the moving axis' positions on its straightness rows, as written: beyond the
    #: spline's domain (its targets) by the readings' scatter where positions are written as
    #: reached. An effect's term held at its end values from the targets on would bend there,
    #: and a slope or level no straightness run sees (a line along the run) would look seen
    reach_mm: tuple[float, float]
    #: the noise variance its smoothing takes as known (UBRE), where its own readings give
    #: fewer than :data:`MIN_OWN_NOISE_DOF` degrees of freedom (:func:`build_shapes`); else None
    known_sigma2: float | None = None


def build_shapes(meas: Measurements, yp: np.ndarray):
    """Shape blocks of every component that has straightness rows, each smoothed by GCV, or
    where its own readings give the noise fewer than :data:`MIN_OWN_NOISE_DOF` degrees of
    freedom (replicates at a target within a run, else GCV's residual), by UBRE with the noise
    pooled over the others (as fitting's ``lsq``, :func:`fitting.machine._machine_noise_um`).
    Only on components whose runs take fewer targets than the periodic search needs
    (:data:`diagnosis.effects.periodic.MIN_TARGETS_PER_PASS`): its smoothing scans are centred on
    GCV's choice, and a periodic error GCV had interpolated, 2.1 um at 5.7 spacings on 50 targets
    read once (the random sweep's seed 80), was lost at UBRE's (BIC -10.6 against +22.6).

    Returns ``(blocks, X_raw (n, p_s))``: X_raw holds ``u_Q * b_j(p)`` on every row.
    """
    parts = []
    for c in COMPONENTS:
        rows = meas.component_rows(c)
        if not np.any(rows):
            continue
        ip = AXES.index(c[0])
        targets = distinct_positions(meas.pos_mm[rows, ip], meas.run[rows])
        if targets.size < 4:
            raise ValueError(f"diagnose: component {c} has {targets.size} distinct positions; at least 4 are needed")
        if targets.size - 1 <= MAX_SEGMENTS:
            br = targets
        else:
            br = np.quantile(targets, np.linspace(0.0, 1.0, MAX_SEGMENTS + 1))
        n_eff = int(rows.sum()) - int(np.sum(meas.nuisance_per_run[np.unique(meas.run[rows])]))
        spline, X, Bp = _basis(meas, c, rows, br)
        dr = DemmlerReinsch(Bp, yp[rows], spline.penalty, n_eff, targets.size)
        parts.append((c, rows, targets, targets_of_one_run(meas, rows, ip), br, n_eff, spline, X, Bp, dr,
                      _replicate_noise(meas, yp, rows, ip)))
    from .effects.periodic import MIN_TARGETS_PER_PASS  # here: the effects import this module

    known, weak_noise = pool_own_noise([rep if rep[1] else dr.own_noise(dr.gcv_choose())
                                        for *_, dr, rep in parts])
    weak = {c for (c, _, _, n_run, *_), w in zip(parts, weak_noise) if w and n_run < MIN_TARGETS_PER_PASS}
    blocks, cols = [], []
    start = 0
    for c, rows, targets, n_run, br, n_eff, spline, X, Bp, dr, _ in parts:
        s2 = known if c in weak else None
        lam = dr.choose(s2)
        mids = _unresolved_midpoints(meas, c, rows, br, lam)
        if mids.size:  # the same lam: the curvature penalty is the same integral in any basis
            spline, X, Bp = _basis(meas, c, rows, np.sort(np.concatenate([br, mids])))
            dr = DemmlerReinsch(Bp, yp[rows], spline.penalty, n_eff, targets.size)
        p = meas.pos_mm[rows, AXES.index(c[0])]
        blocks.append(ShapeBlock(c, spline, slice(start, start + spline.k), spline.penalty, lam, rows,
                                 targets.size, n_run, dr,
                                 (float(p.min()), float(p.max())), s2))
        cols.append(X)
        start += spline.k
    if not blocks:
        raise ValueError("diagnose: no straightness rows; the straightness model needs them")
    return blocks, np.hstack(cols)


def _replicate_noise(meas: Measurements, yp: np.ndarray, rows: np.ndarray, ip: int) -> tuple[float, int]:
    """``(sigma^2, dof)`` of the projected readings ``yp`` (n,) of one run at one target, pooled
    over the component's straightness ``rows`` (n,) bool; (nan, 0) where no target is read twice
    in a run."""
    idx = np.flatnonzero(rows)
    target = np.unique(at_targets(meas, rows, ip)[idx], return_inverse=True)[1].ravel()
    return within_group_variance(meas.run[idx].astype(np.int64) * (target.max() + 1) + target, yp[idx])


def at_targets(meas: Measurements, rows: np.ndarray, ip: int) -> np.ndarray:
    """(n,) positions of axis ``ip`` on every row, the straightness ``rows`` (n,) bool of one
    component at their targets (:func:`fitting.component.cluster_positions`' centres), as
    fitting's ``lsq`` takes them: readings of one target written 1e-4-0.05 mm apart (as reached,
    or rounded to float32) would otherwise alone determine the shape's directions that vanish at
    every target, and a near-zero smoothing fits the noise between them (YX and ZY shapes of 0.8
    and 2.9 mm from 14 and 6 targets on the random sweep's seed 34). Other rows keep theirs."""
    p = meas.pos_mm[:, ip].copy()
    if np.any(rows):
        gid, centres = cluster_positions(p[rows], TARGET_TOL_MM, meas.run[rows])
        p[rows] = centres[gid]
    return p


def _basis(meas: Measurements, comp: str, rows: np.ndarray, breaks_mm: np.ndarray):
    """Component ``comp``'s line-free spline on ``breaks_mm``, its columns ``u_Q b_j(p)`` on
    every row (n, k), its straightness ``rows`` (n,) bool at their targets (:func:`at_targets`),
    and those columns projected (run nuisance off, rows weighted) on ``rows``:
    ``(spline, X (n, k), Bp (rows.sum(), k))``."""
    ip, iq = AXES.index(comp[0]), AXES.index(comp[1])
    spline = LineFreeSpline(breaks_mm)
    X = np.zeros((meas.n, spline.k))
    vis = meas.u[:, iq] != 0.0
    X[vis] = spline.design(at_targets(meas, rows, ip)[vis]) * meas.u[vis, iq][:, None]
    return spline, X, meas.project(X)[rows]


def _unresolved_midpoints(meas: Measurements, comp: str, rows: np.ndarray, breaks_mm: np.ndarray,
                          lam: float) -> np.ndarray:
    """Midpoints of the knot intervals ``breaks_mm`` (m+1,) of component ``comp`` (straightness
    ``rows`` (n,) bool, smoothing ``lam``) where the diagonals see a form that the straightness
    runs leave unknown: (j,) mm, 0 <= j <= m.

    The straightness runs fix the shape at their targets only; the diagonal runs see it between
    them. With knots at the targets alone the joint model forces the shape there to the cubic
    through the targets, and whatever the guideway does between them is left to the diagonals'
    residual, where an effect the diagonals see (a positioning error, an Abbe tilt) takes it.
    A knot at the midpoint of an interval lets the penalised fit bend there at the cost of its
    roughness prior (the smoothing spline's knots lie at every data position: Wahba 1990, §1.3;
    a regression spline may thin them, Ruppert 2002). It is added where that prior, at the
    smoothing the straightness runs chose (``lam``; the curvature penalty is the same integral
    in any basis), leaves the shape's posterior sd at the midpoint above
    :data:`MIDPOINT_POSTERIOR_SD_NOISE` readings' (:data:`MIDPOINT_POSTERIOR_SD_NOISE_SPARSE` on
    fewer targets than a periodic search needs) (the smoothing spline as a Gaussian process,
    Wahba 1983: covariance sigma^2 (B'B + lam Omega)^-1 of the coefficients), and a diagonal that
    sees the component takes a position inside the interval. Where the targets are dense the
    prior pins the shape between them and nothing is added (the simulated plans' 25-60 targets
    per axis), so the shapes do not follow the diagonals' own features there either.
    """
    from .effects.periodic import MIN_TARGETS_PER_PASS  # here: the effects import this module

    ip, iq = AXES.index(comp[0]), AXES.index(comp[1])
    diag = diagonal_rows(meas, comp[0], comp[1])
    if not diag.any() or breaks_mm.size - 1 >= MAX_SEGMENTS:  # quantile knots: the penalty rules
        return np.zeros(0)
    d = distinct_positions(meas.pos_mm[diag, ip], meas.run[diag])
    inside = np.bincount(np.searchsorted(breaks_mm, d[(d > breaks_mm[0]) & (d < breaks_mm[-1])]),
                         minlength=breaks_mm.size)[1:]
    mids = (0.5 * (breaks_mm[:-1] + breaks_mm[1:]))[inside > 0]
    if not mids.size:
        return mids
    # the projected design on the straightness rows only (whole runs: project_rows, O(rows k))
    idx = np.flatnonzero(rows)
    spline = LineFreeSpline(np.sort(np.concatenate([breaks_mm, mids])))
    Bp = meas.project_rows(spline.design(at_targets(meas, rows, ip)[idx]) * meas.u[idx, iq][:, None], idx)
    b = spline.design(mids)  # (j, k)
    var = np.einsum("ij,ji->i", b, np.linalg.solve(Bp.T @ Bp + lam * spline.penalty, b.T))  # / sigma^2
    bound = MIDPOINT_POSTERIOR_SD_NOISE_SPARSE if breaks_mm.size < MIN_TARGETS_PER_PASS else MIDPOINT_POSTERIOR_SD_NOISE
    keep = np.flatnonzero(var > bound**2)
    room = MAX_SEGMENTS - (breaks_mm.size - 1)
    keep = keep[np.argsort(-var[keep], kind="stable")[:room]]  # the most uncertain, within the cap
    return np.sort(mids[keep])


def penalty_matrix(blocks, p_total: int, lam_override: dict | None = None) -> np.ndarray:
    """(p_total, p_total) block-diagonal lam_c * Omega_c (zeros for effect columns)."""
    P = np.zeros((p_total, p_total))
    for b in blocks:
        lam = (lam_override or {}).get(b.comp, b.lam)
        P[b.cols, b.cols] = lam * b.omega
    return P
