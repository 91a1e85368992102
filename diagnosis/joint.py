"""One joint penalised linear model over every run of a machine.

Model (all rows, after each run's nuisance is projected out, :meth:`Measurements.project`):

    M y = M [B_1 ... B_6 | E_1 ... E_m] theta + noise,
    minimise ||M y - M X theta||^2 + sum_c lam_c c_c' Omega_c c_c

B_c the line-free cubic spline basis of straightness component c (values u_Q * b(p) on every row,
so diagonal runs see the components they cross), Omega_c its roughness penalty, E_j the columns
of accepted effects (unpenalised). Frisch-Waugh-Lovell: profiling the per-run nuisance out by the
projection M is exact, also with the penalty (Wand & Ormerod 2008 for the O'Sullivan penalty).

Tests of a candidate use the Schur complement of the current normal matrix, so a candidate with
k columns on r rows costs O(r p k + p^2 k) (p = current parameters), never a refit.

Effective degrees of freedom ``edf = tr(A^-1 G)`` (A = G + P); residual variance
``sigma^2 = RSS / (n - n_nuisance - edf)`` (Ruppert, Wand & Carroll 2003, §3.14).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .data import Measurements

__all__ = ["FitState", "Columns", "cross_rows", "Extension", "BlockPenaltyPath", "PathPoint", "bic", "evidence_parts",
           "small_sample_gain", "make_folds", "whitener"]


def bic(rss: float, edf: float, n_eff: int) -> float:
    """Bayesian information criterion of a Gaussian linear smoother, nuisance omitted (common to
    every model): ``n log(RSS/n) + log(n) edf`` (Schwarz 1978; edf for penalised fits, Hastie &
    Tibshirani 1990 §3.5)."""
    return float(n_eff * np.log(max(rss, 1e-300) / n_eff) + np.log(n_eff) * edf)


def evidence_parts(rss_without: float, rss_with: float, dof_with: float, n_eff: float) -> tuple[float, float]:
    """The evidence parts of a term's gain: the likelihood ratio ``n log(RSS0/RSS1)`` of the BIC
    gain and its F form ``dof1 (RSS0 - RSS1) / RSS1`` (:func:`small_sample_gain`); RSS1 > 0."""
    return (float(n_eff * np.log(max(rss_without, 1e-300) / rss_with)),
            float(dof_with * (rss_without - rss_with) / rss_with))


def small_sample_gain(delta_bic: float, rss_without: float, rss_with: float, dof_with: float, n_eff: int) -> float:
    """``delta_bic`` (BIC without a term minus with it) with its likelihood-ratio part
    ``n log(RSS0/RSS1)`` replaced by the F form ``dof1 (RSS0 - RSS1) / RSS1``: the drop in RSS
    against the unbiased noise variance RSS1 / dof1 of the larger model, dof1 = n - edf1.

    The likelihood ratio takes the noise variance as RSS1 / n, which is low by dof1 / n; when the
    straightness shapes spend much of the data (one run per component: edf ~ half of n) that
    inflates the statistic by n / dof1 and passes terms that an F test at the same level would not.
    Where dof1 ~ n the two agree; for a large term (RSS0 >> RSS1) the F form is the larger.
    The diagnosis accepts (and keeps) a term only when both forms pass its threshold."""
    if not (rss_with > 0.0 and dof_with > 0.0):
        return float(delta_bic)
    lr, f_part = evidence_parts(rss_without, rss_with, dof_with, n_eff)
    return float(delta_bic - lr + f_part)


#: Reciprocal condition number below which a normal matrix counts as singular: some combination of
#: its unpenalised effect columns is not determined by the rows it was built from (e.g. two
#: squareness angles from the two body diagonals left in a cross-validation fold). Cholesky still
#: succeeds on such a matrix and returns that combination amplified by ~1/rcond; below this bound
#: the pseudo-inverse (minimum-norm solution) is used instead, which leaves it at zero. Double
#: precision resolves ~1e-16; well-posed joint fits here stay above ~1e-9.
RCOND_SINGULAR = 1e-12
#: A held-out row's prediction is estimable when the part of its design row outside the row
#: space of the training normal matrix is below this fraction of the row: ~sqrt(RCOND_SINGULAR),
#: the relative accuracy of that row space's basis.
ESTIMABLE_TOL = 1e-6
#: A held-out run is predicted from the training data, not from the roughness prior alone, when
#: some row of it has more than this share of its design (squared, per column) on columns the
#: training rows measure, each column counted by the share of its information (Gram diagonal)
#: the training rows hold. Exactly 0 for a component measured by one run (or by runs all in the
#: held-out fold): its penalised shape is then solved by the prior, which predicts it flat, and
#: the "error" is the shape itself. The bound is the tolerance of "none" (ESTIMABLE_TOL).
PRIOR_ONLY_SHARE = ESTIMABLE_TOL


def _cholesky_ok(A: np.ndarray):
    """Lower Cholesky factor of A, or None when A is not numerically positive definite
    (factorisation fails, or its reciprocal condition number is below :data:`RCOND_SINGULAR`)."""
    try:
        c, low = sla.cho_factor(A, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    rcond, info = sla.lapack.dpocon(c, float(np.abs(A).sum(axis=0).max()), uplo="L")
    if info != 0 or not rcond >= RCOND_SINGULAR:
        return None
    return c, low


def _pinv_spd(A: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of a symmetric positive semidefinite matrix, eigenvalues below
    RCOND_SINGULAR x the largest treated as zero."""
    W = whitener(A)
    return W @ W.T


def whitener(A: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """(k, r) W with ``W' A W = I_r`` on the range of the symmetric positive semidefinite A
    (k, k), eigenvalues below RCOND_SINGULAR x the largest, or below ``floor``, treated as zero
    (r may be 0)."""
    e, V = np.linalg.eigh(0.5 * (A + A.T))
    keep = e > max(floor, RCOND_SINGULAR * max(float(e.max(initial=0.0)), 1e-300))
    return V[:, keep] / np.sqrt(e[keep])


def _inv_spd(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive (semi)definite matrix; pseudo-inverse if singular."""
    c = _cholesky_ok(A)
    if c is None:
        return _pinv_spd(A)
    return sla.cho_solve(c, np.eye(A.shape[0]), check_finite=False)


#: Least share of its own information (E'E) that a direction of extra columns must keep given
#: the state for the Schur complement to invert it (:func:`_schur_inverse`). Below it the state
#: already holds the direction, and what is left of it is the rounding of ``E'E - C' A^-1 C``:
#: on the random sweep's seed 19 (tests/foreign_fuzz.py) a positioning shape seen by one body
#: diagonal, along which an unmeasured component's free shape already stood, kept 1e-13 in every
#: direction, and its inverse fitted the data exactly by rounding (residual 0 from 6e4, a
#: 5e5 BIC gain). Positions written as reached hold such directions at their scatter over the
#: shapes' knot spacing: on seed 3 (three body diagonals, scattered +-20 um on each axis about
#: their targets on the line) a positioning shape of Z, 8 segments of 74 mm, that the diagonals
#: see only in combination with the straightness shapes kept 1e-8-1e-6 of its information in
#: a direction, and became an identifiable 421 +- 0.7 um term, applied (clean: 6700 +- 5900 um,
#: not identifiable). At this share (an amplitude of 1e-3 of itself, the noise amplified 1000x
#: in its estimate) no direction the runs tell apart is lost: the suite and the random sweep's
#: findings are those at 1e-8.
MIN_INFORMATION_SHARE = 1e-6


def _schur_inverse(S: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Inverse of extra columns' Schur complement S (k, k), pseudo-inverse if singular. It is
    equilibrated by the diagonal of their E'E = D before the rank check, so that a combination of
    the columns the state already holds is found whatever the columns' units (a scale in um/mm
    beside spline coefficients): it gets the pseudo-inverse's zero, not a 1/rounding gain. So do
    directions that keep less than :data:`MIN_INFORMATION_SHARE` of their own information, however
    alike the columns' remnants are among themselves."""
    sc = np.sqrt(np.diag(D))
    sc = np.where(sc > 0.0, sc, 1.0)
    Se = S / np.outer(sc, sc)
    W = whitener(Se, MIN_INFORMATION_SHARE)
    return (_inv_spd(Se) if W.shape[1] == Se.shape[0] else W @ W.T) / np.outer(sc, sc)


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for symmetric positive (semi)definite A (minimum-norm solution if singular)."""
    c = _cholesky_ok(A)
    if c is None:
        return _pinv_spd(A) @ b
    return sla.cho_solve(c, b, check_finite=False)


def make_folds(meas: Measurements, k: int) -> np.ndarray:
    """(R,) fold index of every run, stratified so that runs of one kind spread over folds.

    Runs are grouped by (test, axis, direction); within a group they are ordered by condition,
    temperature and fixed-axis position, and dealt to folds in turn from a group-dependent start,
    so that the training part of every fold keeps runs of each kind, condition, temperature and
    offset whenever the group has two or more of them.
    """
    R = meas.R
    key_group = np.char.add(np.char.add(meas.run_test.astype(str), meas.run_axis.astype(str)),
                            meas.run_direction.astype(str))
    cut = np.add.reduceat(meas.cutting.astype(float), meas.starts) / meas.counts
    if meas.temperature_c is not None:
        temp = np.add.reduceat(meas.temperature_c, meas.starts) / meas.counts
    else:
        temp = np.zeros(R)
    mid = np.add.reduceat(meas.pos_mm, meas.starts, axis=0) / meas.counts[:, None]
    groups, gi = np.unique(key_group, return_inverse=True)
    order = np.lexsort((mid[:, 2], mid[:, 1], mid[:, 0], np.round(temp, 0), cut, gi))
    folds = np.empty(R, dtype=np.int64)
    start = 0
    for g in range(groups.size):
        members = order[gi[order] == g]
        folds[members] = (start + np.arange(members.size)) % k
        start += members.size
    return folds


@dataclass
class Extension:
    """Result of testing extra columns against a :class:`FitState`."""

    rss: float
    edf: float
    theta: np.ndarray  # (k,) estimate of the extra columns
    cov_unscaled: np.ndarray  # (k, k): covariance / sigma^2 of theta
    bic: float


class Columns:
    """The projected design ``Xp`` (n, p) of a :class:`FitState`: its base block (n, n_base), the
    straightness shapes, held once and shared by every state of one diagnosis, beside the state's
    own effect columns (n, p - n_base).

    A diagnosis builds a state per accepted effect, per ablation and per alias swap; each differs
    from the first only in a few effect columns. Copying the whole design into each (as
    ``np.hstack`` and ``np.take`` do) held 7 copies of it at the peak: 2.25 GiB at 105 000 points
    and 366 base columns (``benchmarks.diagnosis --targets 1000``), linear in the points.

    Supports what the states and effects use: ``X.shape``, ``X[rows]`` and ``X[rows, cols]``
    (``rows`` an index, bool mask or slice; ``cols`` a slice or an index, not both arrays; a copy,
    as numpy's fancy indexing makes), ``X @ v``, ``X.T @ E`` and ``np.asarray(X)``.
    """

    def __init__(self, base: np.ndarray, extra: np.ndarray | None = None):
        self.base = base
        self.extra = np.zeros((base.shape[0], 0)) if extra is None else extra
        self.n_base = base.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.base.shape[0], self.n_base + self.extra.shape[1]

    @property
    def T(self) -> "_ColumnsT":
        return _ColumnsT(self)

    def _rows(self, rows) -> np.ndarray:
        if not self.extra.shape[1]:
            return self.base[rows]
        if isinstance(rows, slice):
            return np.hstack([self.base[rows], self.extra[rows]])
        idx = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows)
        out = np.empty((idx.size, self.shape[1]))
        # no (m, n_base) temporary (mode 'raise' would buffer the output; the indices are the caller's rows)
        np.take(self.base, idx, axis=0, out=out[:, : self.n_base], mode="wrap")
        out[:, self.n_base:] = self.extra[idx]
        return out

    def __getitem__(self, key) -> np.ndarray:
        rows, cols = key if isinstance(key, tuple) else (key, slice(None))
        if isinstance(cols, slice) and cols == slice(None):
            return self._rows(rows)
        if not isinstance(rows, slice) and not isinstance(cols, slice):
            raise TypeError("Columns: index rows or columns by a slice (numpy would pair two index arrays)")
        idx = np.arange(self.shape[1])[cols]
        nb = self.n_base
        if not idx.size or idx.min() >= nb:  # effect columns only
            return self.extra[rows][:, idx - nb]
        if idx.max() < nb:
            return self.base[rows, cols]
        return self._rows(rows)[:, idx]

    def gram(self) -> np.ndarray:
        """(p, p) ``X' X``."""
        if not self.extra.shape[1]:
            return self.base.T @ self.base
        C = self.base.T @ self.extra
        return np.block([[self.base.T @ self.base, C], [C.T, self.extra.T @ self.extra]])

    def __matmul__(self, v: np.ndarray) -> np.ndarray:
        nb = self.n_base
        out = self.base @ v[:nb]
        return out + self.extra @ v[nb:] if self.extra.shape[1] else out

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self._rows(slice(None))
        return out if dtype is None else out.astype(dtype)

    def append(self, Ep: np.ndarray) -> "Columns":
        """The same columns with effect columns ``Ep`` (n, k) after them."""
        return Columns(self.base, np.hstack([self.extra, Ep]))

    def keep(self, cols: np.ndarray) -> "Columns":
        """Only the columns ``cols`` (increasing indices, every base column among them)."""
        cols = np.asarray(cols)
        nb = self.n_base
        if not np.array_equal(cols[:nb], np.arange(nb)):
            raise ValueError("Columns.keep: the base columns are kept, in order")
        return Columns(self.base, np.take(self.extra, cols[nb:] - nb, axis=1))


class _ColumnsT:
    """``Columns.T``: only ``X.T @ E`` (E (n,) or (n, k)), the base block's products stacked on
    the effect columns'."""

    def __init__(self, X: Columns):
        self.X = X

    def __matmul__(self, E: np.ndarray) -> np.ndarray:
        X = self.X
        top = X.base.T @ E
        if not X.extra.shape[1]:
            return top
        return np.concatenate([top, X.extra.T @ E], axis=0)


#: Size of a gather of design rows below which :func:`cross_rows` gathers (bytes): 32 MiB.
CROSS_GATHER_BYTES = 32 * 2**20


def cross_rows(X, rows: np.ndarray, E: np.ndarray) -> np.ndarray:
    """(p, k) ``X[rows]' E``: X (n, p) an array or :class:`Columns`, ``rows`` (m,) int, ``E``
    (m, k) the columns there. Where the gathered rows would be large (over
    :data:`CROSS_GATHER_BYTES`, and more than E spread over every row, m p > n k), E is spread
    over all n rows (zeros elsewhere) instead: a drift column or a body diagonal's term touches
    most rows, and at 105 000 points their gather (0.3 GB) was the diagnosis' peak. Smaller
    gathers stay: they take fewer operations (m of the n rows)."""
    n, p = X.shape
    rows = np.asarray(rows)
    if rows.size * p * 8 <= CROSS_GATHER_BYTES or rows.size * p <= n * E.shape[1]:
        return X[rows].T @ E
    full = np.zeros((n, E.shape[1]))
    full[rows] = E
    return X.T @ full


class FitState:
    """The current joint model: design columns, penalty, solution and fold Gram matrices.

    Parameters
    ----------
    meas : Measurements
    Xp : (n, p) projected design (:class:`Columns`, or an array: its base block); yp : (n,)
        projected data.
    pen : (p, p) penalty matrix (already scaled by the smoothing parameters).
    folds : (R,) fold of each run, or None (no cross-validation).
    """

    def __init__(self, meas: Measurements, Xp: np.ndarray, yp: np.ndarray, pen: np.ndarray, folds=None,
                 G=None, Gf=None, n_base: int | None = None):
        self.meas = meas
        self.Xp = Xp if isinstance(Xp, Columns) else Columns(np.asarray(Xp))
        self.yp = yp
        self.pen = pen
        #: leading columns that are never dropped (the straightness shapes); candidates cache
        #: their cross products with these (:meth:`extend` ``C0``)
        self.n_base = self.Xp.shape[1] if n_base is None else int(n_base)
        if self.n_base != self.Xp.n_base:
            raise ValueError(f"FitState: n_base {self.n_base} is not the design's base block ({self.Xp.n_base})")
        Xp = self.Xp
        self.n_eff = meas.n - meas.n_nuisance
        self.G = Xp.gram() if G is None else G
        self.b = Xp.T @ yp
        self.yy = float(yp @ yp)
        self.folds = folds
        if folds is not None:
            self.row_fold = folds[meas.run]
            self.K = int(folds.max()) + 1
            onehot = self.row_fold[:, None] == np.arange(self.K)[None, :]  # (n, K)
            if Gf is None:
                # one fold's rows at a time: a copy of the whole design, sorted by fold, was the
                # largest transient of the first state
                Gf = np.empty((self.K, self.p, self.p))
                for f in range(self.K):
                    Xf = Xp[np.flatnonzero(self.row_fold == f)]
                    Gf[f] = Xf.T @ Xf
            self.Gf = Gf
            self.bf = (Xp.T @ (onehot * yp[:, None])).T  # (K, p)
        self._solve()

    def _solve(self):
        A = self.G + self.pen
        self.Ainv = _inv_spd(A)
        self.theta = self.Ainv @ self.b
        t = self.theta
        self.rss = max(float(self.yy - 2 * t @ self.b + t @ self.G @ t), 0.0)
        self.edf = float(np.sum(self.Ainv * self.G))  # tr(A^-1 G), both symmetric
        self.bic = bic(self.rss, self.edf, self.n_eff)

    @property
    def p(self) -> int:
        return self.Xp.shape[1]

    @property
    def sigma2(self) -> float:
        dof = self.n_eff - self.edf
        return self.rss / dof if dof > 0 else float("nan")

    def residual(self) -> np.ndarray:
        return self.yp - self.Xp @ self.theta

    # ---------------------------------------------------------------- candidates
    def extend(self, Ep: np.ndarray, rows: np.ndarray | None = None, C0: np.ndarray | None = None,
               C: np.ndarray | None = None) -> Extension:
        """Test projected columns, unpenalised, by the Schur complement.

        ``Ep`` (n, k) on every row, or (m, k) on the rows ``rows`` (m,) int (zero elsewhere).
        ``C0`` (n_base, k): ``Xp[:, :n_base]' Ep`` if known (it does not change between states);
        ``C`` (p, k): the whole ``Xp' Ep`` if known (it does not change with the penalty).
        """
        if rows is None:
            rows = np.flatnonzero(np.any(Ep != 0.0, axis=1))
            E = Ep[rows]
        else:
            E = Ep
        if C is None and C0 is None:
            C = cross_rows(self.Xp, rows, E)  # (p, k)
        elif C is None:  # cached cross products with the base columns, only the effect columns here
            C = np.vstack([C0, self.Xp[rows, self.n_base:].T @ E])
        D = E.T @ E
        e = E.T @ self.yp[rows]
        Z = self.Ainv @ C
        S = D - C.T @ Z
        S = 0.5 * (S + S.T)
        Sinv = _schur_inverse(S, D)
        th_e = Sinv @ (e - Z.T @ self.b)
        th_x = self.theta - Z @ th_e
        rss = float(self.yy - 2 * (th_x @ self.b + th_e @ e)
                    + th_x @ self.G @ th_x + 2 * th_x @ C @ th_e + th_e @ D @ th_e)
        rss = max(rss, 0.0)
        # tr(M^-1 G_full) = (p + k) - tr((M^-1)_11 P),  (M^-1)_11 = A^-1 + Z S^-1 Z'
        trAP = self.p - self.edf  # tr(A^-1 P)
        ZPZ = Z.T @ self.pen @ Z
        edf = (self.p + E.shape[1]) - (trAP + float(np.sum(Sinv * ZPZ)))
        return Extension(rss, edf, th_e, Sinv, bic(rss, edf, self.n_eff))

    def schur(self, C: np.ndarray, D: np.ndarray) -> np.ndarray:
        """(k, k) penalised information about extra columns E given every column of the state:
        the Schur complement ``E'E - C' A^-1 C``, from ``C`` (p, k) = ``Xp' E`` and ``D`` (k, k)
        = ``E' E``. Its inverse times sigma^2 is the columns' covariance in the extended model."""
        S = D - C.T @ (self.Ainv @ C)
        return 0.5 * (S + S.T)

    def add(self, Ep: np.ndarray) -> "FitState":
        """A new state with the projected columns Ep (n, k) appended (unpenalised)."""
        C = self.Xp.T @ Ep
        D = Ep.T @ Ep
        G = np.block([[self.G, C], [C.T, D]])
        k = Ep.shape[1]
        pen = np.zeros((self.p + k, self.p + k))
        pen[: self.p, : self.p] = self.pen
        Gf = None
        if self.folds is not None:
            rows = np.flatnonzero(np.any(Ep != 0.0, axis=1))
            Xr, Er = self.Xp[rows], Ep[rows]
            oh = (self.row_fold[rows][:, None] == np.arange(self.K)[None, :]).astype(float)  # (m, K)
            EK = (oh[:, :, None] * Er[:, None, :]).reshape(rows.size, self.K * k)  # (m, K k)
            Cf = (Xr.T @ EK).reshape(self.p, self.K, k).transpose(1, 0, 2)  # (K, p, k)
            Df = (EK.T @ Er).reshape(self.K, k, k)
            Gf = np.empty((self.K, self.p + k, self.p + k))
            Gf[:, : self.p, : self.p] = self.Gf
            Gf[:, : self.p, self.p:] = Cf
            Gf[:, self.p:, : self.p] = Cf.transpose(0, 2, 1)
            Gf[:, self.p:, self.p:] = Df
        return FitState(self.meas, self.Xp.append(Ep), self.yp, pen, self.folds, G=G, Gf=Gf,
                        n_base=self.n_base)

    def with_penalty(self, pen: np.ndarray) -> "FitState":
        """The same columns with another penalty (new smoothing parameters)."""
        return FitState(self.meas, self.Xp, self.yp, pen, self.folds, G=self.G,
                        Gf=self.Gf if self.folds is not None else None, n_base=self.n_base)

    def at_penalty(self, pen: np.ndarray) -> "FitState":
        """The same columns with another penalty, without cross-validation folds: a cheap state
        (one p x p factorisation) for comparing smoothing parameters by BIC."""
        st = FitState.__new__(FitState)
        st.meas, st.Xp, st.yp, st.pen, st.n_base = self.meas, self.Xp, self.yp, pen, self.n_base
        st.n_eff, st.G, st.b, st.yy, st.folds = self.n_eff, self.G, self.b, self.yy, None
        st._solve()
        return st

    def drop(self, cols: np.ndarray) -> "FitState":
        """A new state without the columns ``cols`` (indices; effect columns only)."""
        cols = np.asarray(cols)
        if cols.size and cols.min() < self.n_base:
            raise ValueError("drop: only effect columns (index >= n_base) can be dropped")
        keep = np.setdiff1d(np.arange(self.p), cols)
        Gf = self.Gf[:, keep[:, None], keep[None, :]] if self.folds is not None else None
        return FitState(self.meas, self.Xp.keep(keep), self.yp, self.pen[np.ix_(keep, keep)], self.folds,
                        G=self.G[np.ix_(keep, keep)], Gf=Gf, n_base=self.n_base)

    # ---------------------------------------------------------------- cross-validation
    def _effect_information(self, A: np.ndarray, cols: np.ndarray, other: np.ndarray) -> np.ndarray:
        """Information about the columns ``cols`` in the unpenalised normal matrix ``A``: their
        Schur complement given every other column (a tiny relative ridge keeps directions no
        data determine, e.g. a spline segment without points, from breaking the factorisation)."""
        Aee, Aeo, Aoo = A[np.ix_(cols, cols)], A[np.ix_(cols, other)], A[np.ix_(other, other)]
        if not other.size:
            return Aee
        ridge = 1e-10 * max(float(np.diag(Aoo).max()), 1e-300)
        try:
            c = sla.cho_factor(Aoo + ridge * np.eye(other.size), lower=True, check_finite=False)
            Z = sla.cho_solve(c, Aeo.T, check_finite=False)
        except np.linalg.LinAlgError:
            Z = _pinv_spd(Aoo) @ Aeo.T
        S = Aee - Aeo @ Z
        return 0.5 * (S + S.T)

    def information_kept_in_folds(self, cols: np.ndarray) -> np.ndarray:
        """(K,) share of the data's information about the columns ``cols`` that each fold's
        training runs keep: mean generalised eigenvalue of (fold, all runs) unpenalised Schur
        complements, in [0, 1]. A fold that holds the runs carrying most of an effect (the one
        run at another offset of an Abbe term) keeps little: a penalised fit still returns an
        estimate there, but it extrapolates the roughness prior, so that run's held-out error
        does not test the effect."""
        cols = np.asarray(cols)
        other = np.setdiff1d(np.arange(self.p), cols)
        W = whitener(self._effect_information(self.G, cols, other))  # full^(-1/2) on its range
        out = np.empty(self.K)
        for f in range(self.K):
            Sf = self._effect_information(self.G - self.Gf[f], cols, other)
            out[f] = float(np.clip(np.trace(W.T @ Sf @ W) / max(W.shape[1], 1), 0.0, 1.0))
        return out

    def cv_residual(self) -> np.ndarray:
        """(n,) residual of every row predicted by the model fitted without its run's fold.

        The held-out run's nuisance (line or constant) is refitted to the residual, which is
        what the projection already did to its rows: comparing a held-out run with a model
        always leaves its set-up line free (contracts §1).

        When the training runs of a fold do not determine the model (its normal matrix is
        singular, :data:`RCOND_SINGULAR`: e.g. three squareness angles from the two body
        diagonals left when the third is held out), a held-out row is predicted only if its
        prediction is estimable (its design row lies in the row space of the normal matrix:
        every solution then predicts it alike, Searle 1971 §5.4) on every row of its run; other
        runs are NaN: they cannot be predicted from the other runs, so they give no
        out-of-sample error. So are runs that see only columns the training rows do not measure
        (:data:`PRIOR_ONLY_SHARE`: a component measured by that one run), which the penalty
        alone would predict.
        """
        if self.folds is None:
            raise ValueError("no folds")
        out = np.empty(self.meas.n)
        g_diag = np.diag(self.G)
        for f in range(self.K):
            r = self.row_fold == f
            A = self.G - self.Gf[f] + self.pen
            rhs = self.b - self.bf[f]
            with np.errstate(invalid="ignore", divide="ignore"):
                kept = np.where(g_diag > 0, np.clip(1.0 - np.diag(self.Gf[f]) / g_diag, 0.0, 1.0), 0.0)
            X2 = self.Xp[r] ** 2
            share = (X2 @ kept) / np.maximum(X2.sum(axis=1), 1e-300)
            runs = self.meas.run[r]
            seen = np.zeros(self.meas.R, dtype=bool)
            seen[runs[share > PRIOR_ONLY_SHARE]] = True
            prior_only = ~seen[runs]
            c = _cholesky_ok(A)
            if c is not None:
                th = sla.cho_solve(c, rhs, check_finite=False)
                out[r] = np.where(prior_only, np.nan, self.yp[r] - self.Xp[r] @ th)
                continue
            e, V = np.linalg.eigh(0.5 * (A + A.T))
            keep = e > RCOND_SINGULAR * max(float(e.max()), 0.0)
            Vk, ek = V[:, keep], e[keep]
            th = Vk @ ((Vk.T @ rhs) / ek)  # minimum-norm solution
            Xr = self.Xp[r]
            off = np.linalg.norm(Xr - (Xr @ Vk) @ Vk.T, axis=1)  # part outside the row space
            estimable = off <= ESTIMABLE_TOL * np.maximum(np.linalg.norm(Xr, axis=1), 1e-300)
            # a run is compared whole (its set-up line is refitted over all its rows)
            runs = self.meas.run[r]
            bad_runs = np.unique(runs[~estimable])
            estimable &= ~np.isin(runs, bad_runs) & ~prior_only
            out[r] = np.where(estimable, self.yp[r] - Xr @ th, np.nan)
        return out


class BlockPenaltyPath:
    """A state's fits with one penalised block's penalty replaced by ``lam * Omega``, for many
    (Omega, lam), each at the cost of k x k operations (k the block's columns) instead of a
    p x p factorisation.

    With J the block's columns and O every other column, ``A(lam) = G + P`` has the fixed part
    ``A_OO = G_OO + P_OO``; the Schur complement ``S(lam) = M + lam Omega``, ``M = G_JJ - G_JO
    A_OO^-1 G_OJ``, carries the whole dependence on lam. With ``Omega = L L'`` and ``L^-1 M L^-T
    = V diag(mu) V'``, ``S(lam)^-1 = T diag(1 / (mu + lam)) T'`` (``T = L^-T V``, ``T' Omega T
    = I``), so the solution, the RSS, ``edf = tr(A^-1 G)``, the penalised RSS, a candidate's
    Schur test (:meth:`FitState.extend`) and ``log det`` of the base block are sums over mu
    (Demmler & Reinsch 1975, with the other columns profiled out).

    Parameters: ``state`` (:class:`FitState`), ``cols`` (slice) the block's columns, which the
    state's penalty does not couple to any other column; ``E`` (m, k_e) extra columns on rows
    ``rows`` (m,) to test at every penalty, ``C`` (p, k_e) = ``Xp[rows]' E``.
    """

    def __init__(self, state: "FitState", cols: slice, E: np.ndarray, rows: np.ndarray, C: np.ndarray):
        st = self.state = state
        p = st.p
        J = np.arange(cols.start, cols.stop)
        O = np.setdiff1d(np.arange(p), J)
        if np.any(st.pen[np.ix_(J, O)] != 0.0):
            raise ValueError("BlockPenaltyPath: the block's penalty is coupled to other columns")
        self.k = J.size
        G, b, P_OO = st.G, st.b, st.pen[np.ix_(O, O)]
        solve_OO, logdet_OO = _spd_solver(G[np.ix_(O, O)] + P_OO)
        # every solve with A_OO at once: G_OJ, b_O, C_O
        Ob = O[O < st.n_base]  # the base block's other columns (for the marginal likelihood)
        GOJ, CO, CJ = G[np.ix_(O, J)], C[O], C[J]
        sol = solve_OO(np.hstack([GOJ, b[O][:, None], CO]))
        H, a, cO = sol[:, : self.k], sol[:, self.k], sol[:, self.k + 1:]
        self.M = _sym(G[np.ix_(J, J)] - GOJ.T @ H)
        self.r = b[J] - H.T @ b[O]
        self.rho = CJ - H.T @ CO
        self.q_O = float(b[O] @ a)
        self.tr_AP_O = float(np.trace(solve_OO(P_OO)))
        PH, Pa, Pc = P_OO @ H, P_OO @ a, P_OO @ cO
        self.Q = _sym(H.T @ PH)
        self.HPa, self.aPa = H.T @ Pa, float(a @ Pa)
        self.HPc, self.cPc, self.aPc = H.T @ Pc, _sym(cO.T @ Pc), cO.T @ Pa
        self.CAC_O, self.aC = _sym(CO.T @ cO), CO.T @ a
        self.D = _sym(E.T @ E)
        self.e = E.T @ st.yp[rows]
        # the base block alone (no effect columns): log det(A_base) = log det(A_ObOb) + log det S_b
        if Ob.size == O.size:
            self.M_b, self.logdet_Ob = self.M, logdet_OO
        else:
            solve_b, self.logdet_Ob = _spd_solver(G[np.ix_(Ob, Ob)] + st.pen[np.ix_(Ob, Ob)])
            self.M_b = _sym(G[np.ix_(J, J)] - G[np.ix_(Ob, J)].T @ solve_b(G[np.ix_(Ob, J)]))

    def prior(self, omega: np.ndarray) -> "_PathAtPrior":
        """The path for the block's penalty ``lam * omega`` (omega (k, k) positive definite)."""
        return _PathAtPrior(self, omega)


def _sym(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + A.T)


def _spd_solver(A: np.ndarray):
    """``(solve, log det)`` of a symmetric positive (semi)definite A: Cholesky, or where A is
    singular (:data:`RCOND_SINGULAR`) its pseudo-inverse and pseudo-determinant, as
    :meth:`FitState._solve` treats the whole normal matrix."""
    c = _cholesky_ok(A)
    if c is not None:
        return (lambda B: sla.cho_solve(c, B, check_finite=False)), 2.0 * float(np.sum(np.log(np.diag(c[0]))))
    W = whitener(A)  # its columns are eigenvectors over sqrt(eigenvalue)
    return (lambda B: W @ (W.T @ B)), -2.0 * float(np.sum(np.log(np.linalg.norm(W, axis=0))))


@dataclass
class PathPoint:
    """One (Omega, lam) of a :class:`BlockPenaltyPath`: the state's BIC, RSS, edf and penalised
    RSS without (``*0``) and with (``*1``, the candidate's Schur test as :meth:`FitState.extend`
    computes it) the extra columns, and ``log det`` of the base block's penalised normal matrix."""

    bic0: float
    rss0: float
    edf0: float
    q0: float
    bic1: float
    rss1: float
    edf1: float
    q1: float
    logdet_base: float


class _PathAtPrior:
    """:class:`BlockPenaltyPath` for one roughness prior Omega: eigen-decompositions of the block."""

    def __init__(self, path: BlockPenaltyPath, omega: np.ndarray):
        self.path = path
        L = np.linalg.cholesky(_sym(omega))
        Li = sla.solve_triangular(L, np.eye(path.k), lower=True, check_finite=False)
        self.mu, V = np.linalg.eigh(_sym(Li @ path.M @ Li.T))
        T = Li.T @ V  # T' omega T = I, T' M T = diag(mu)
        self.mu_b = np.linalg.eigvalsh(_sym(Li @ path.M_b @ Li.T))
        self.z = T.T @ path.r
        self.rhoT = T.T @ path.rho
        self.QT = _sym(T.T @ path.Q @ T)
        self.HPaT = T.T @ path.HPa
        self.HPcT = T.T @ path.HPc
        self.logdet_omega = 2.0 * float(np.sum(np.log(np.diag(L))))

    def at(self, lam: float) -> PathPoint:
        """The fits at the block penalty ``lam * omega``."""
        pa, st = self.path, self.path.state
        p, n = st.p, st.n_eff
        d = 1.0 / (self.mu + lam)
        u = d * self.z  # theta_J = T u
        q0 = float(st.yy - pa.q_O - self.z @ u)
        uQu = float(u @ self.QT @ u)
        pen_O = pa.aPa - 2.0 * float(self.HPaT @ u) + uQu  # theta_O' P_OO theta_O
        pen0 = lam * float(u @ u) + pen_O
        rss0 = max(q0 - pen0, 0.0)
        tr_AP = lam * float(d.sum()) + pa.tr_AP_O + float(d @ np.diag(self.QT))
        edf0 = p - tr_AP
        # the extra columns (FitState.extend): Z = A^-1 C, Z_J = T U
        U = d[:, None] * self.rhoT
        CAC = pa.CAC_O + self.rhoT.T @ U
        CAb = pa.aC + U.T @ self.z
        S = _sym(pa.D - CAC)
        r_e = pa.e - CAb
        Sinv = _schur_inverse(S, pa.D)
        th_e = Sinv @ r_e
        q1 = q0 - float(r_e @ th_e)
        # Z' P Z and Z' P theta: the block part and the others' (Z_O = c_O - H Z_J)
        ZPZ = (lam * (U.T @ U) + pa.cPc - self.HPcT.T @ U - U.T @ self.HPcT + U.T @ self.QT @ U)
        ZPt = (lam * (U.T @ u) + pa.aPc - self.HPcT.T @ u - U.T @ self.HPaT + U.T @ (self.QT @ u))
        pen1 = pen0 - 2.0 * float(th_e @ ZPt) + float(th_e @ ZPZ @ th_e)
        rss1 = max(q1 - pen1, 0.0)
        edf1 = (p + pa.D.shape[0]) - (tr_AP + float(np.sum(Sinv * ZPZ)))
        logdet_base = pa.logdet_Ob + self.logdet_omega + float(np.sum(np.log(self.mu_b + lam)))
        return PathPoint(bic(rss0, edf0, n), rss0, edf0, max(q0, 1e-300), bic(rss1, edf1, n), rss1, edf1,
                         max(q1, 1e-300), logdet_base)
