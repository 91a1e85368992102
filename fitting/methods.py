"""The built-in component fitters (registered in :data:`fitting.component.METHODS`).

Every fitter takes a :class:`fitting.component.Prepared` (the component's points sorted by run,
with the per-run line projection ``M``) and returns a :class:`~fitting.component.FitterOutput`
whose shape may carry any straight line: :func:`fitting.component.fit_component` removes the
shape's least-squares line and re-estimates the set-up lines afterwards. Linear-in-parameter
methods solve the joint problem ``e = B c + Z g`` (B the shape basis, Z the per-run ``(1, p)``
columns) by profiling out g exactly: ``min_c ||M e - M B c||`` with ``M = I - Z (Z'Z)^-1 Z'`` the
per-run detrending projection (Frisch-Waugh-Lovell), the shape's linear part removed from B
so that the problem is identifiable.

Methods
-------
``lsq``     penalised least-squares cubic spline (O'Sullivan), smoothing by GCV — default.
``bspline`` the seed paper's algorithm (Feng et al. 2015, §1.1): interpolating cubic B-spline
            through 2 end points + 8 local-maximum-curvature points, worst point added until
            ``max |C(t_i) - P_i| < eps``.
``poly7``   the paper's comparison: 7th-order polynomial (Legendre basis), least squares.
``linear``  the paper's comparison: piecewise-linear interpolation of the target averages.

References
----------
F. O'Sullivan, "A statistical perspective on ill-posed inverse problems", Stat. Sci. 1 (1986).
M. P. Wand, J. T. Ormerod, "On semiparametric regression with O'Sullivan penalized splines",
Aust. N. Z. J. Stat. 50 (2008) 179-198.
P. Craven, G. Wahba, "Smoothing noisy data with spline functions", Numer. Math. 31 (1979).
C. H. Reinsch, "Smoothing by spline functions", Numer. Math. 10 (1967); Demmler & Reinsch,
Numer. Math. 24 (1975) (the eigen-basis that makes the smoothing-parameter search cheap).
Feng, Shen, Yao, Yang, J. Harbin Inst. Technol. 47(7) 2015, doi:10.11918/j.issn.0367-6234.2015.07.004.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import Legendre, Polynomial
from scipy.interpolate import BSpline, make_interp_spline
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import minimize_scalar

from ._ppoly import PiecewisePoly
from .component import FitterOutput, Prepared, register_method

__all__ = [
    "fit_lsq",
    "fit_bspline",
    "fit_poly7",
    "fit_linear",
    "LSQ_MAX_SEGMENTS",
    "BSPLINE_EPS_UM",
    "BSPLINE_N_LMC",
]

# ---------------------------------------------------------------------------------- lsq
#: Upper bound on the number of spline segments of ``lsq``. Knots sit at quantiles of the
#: distinct targets, one per target up to this bound; beyond it the GCV penalty, not the knot
#: count, sets the resolution (Ruppert 2002, "Selecting the number of knots for penalized
#: splines": results are insensitive to the knot count once it is large enough). 100 keeps the
#: eigen-decomposition under ~2 ms while resolving features down to 1 % of the travel.
LSQ_MAX_SEGMENTS = 100

#: Gauss-Legendre 2-point rule on [0, 1]: exact for the quadratic integrand B_j'' B_k''.
_GL2_U = np.array([0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)])

#: Number of log10 steps of the coarse GCV grid over the smoothing parameter before the bounded
#: refinement; 16 decades at 10 per decade.
_GCV_GRID = 161


def _knots(prep: Prepared, max_segments: int) -> np.ndarray:
    """Breakpoints in u = (p - lo)/(hi - lo): quantiles of the distinct targets (one per target
    when there are at most ``max_segments + 1`` of them), ends exactly 0 and 1."""
    span = prep.hi - prep.lo
    cu = (prep.centres_mm - prep.lo) / span
    nseg = int(min(max(cu.size - 1, 1), max_segments))
    if nseg == cu.size - 1:
        br = cu.copy()
    else:
        br = np.quantile(cu, np.linspace(0.0, 1.0, nseg + 1))
    br[0], br[-1] = 0.0, 1.0
    # drop breakpoints closer than 1e-9 of the travel (duplicates from quantiles)
    keep = np.concatenate([[True], np.diff(br) > 1e-9])
    br = br[keep]
    br[-1] = 1.0
    return br


class _PSplineCore:
    """Joint O'Sullivan penalised spline in the Demmler-Reinsch basis (see :func:`fit_lsq`)."""

    def __init__(self, prep: Prepared, max_segments: int = LSQ_MAX_SEGMENTS):
        span = prep.hi - prep.lo
        # each reading at its target (the centre of its positions, Prepared.centres_mm): a
        # position written as reached, or rounded to float32, differs from its target's other
        # readings by 1e-4-0.05 mm, and with knots at the targets those differences alone would
        # determine the spline's directions that vanish at every target: at the GCV's near-zero
        # smoothing they fitted the noise between readings 1e-4 mm apart, a 6-target ZY shape
        # swinging +-4.8 mm between its targets on the random sweep's seed 34
        u = (prep.centres_mm[prep.gid] - prep.lo) / span
        br = _knots(prep, max_segments)
        t = np.concatenate([[0.0] * 3, br, [1.0] * 3])
        K = t.size - 4
        B = BSpline.design_matrix(np.clip(u, 0.0, 1.0), t, 3).toarray()  # (n, K)
        # penalty Omega_jk = int_0^1 B_j'' B_k'' du, exact by 2-point Gauss-Legendre per piece
        h = np.diff(br)
        uq = (br[:-1, None] + h[:, None] * _GL2_U[None, :]).ravel()
        wq = np.repeat(h / 2.0, 2)
        D2 = BSpline(t, np.eye(K), 3)(uq, nu=2)  # (2 nseg, K)
        Om = (D2 * wq[:, None]).T @ D2
        # null space of the penalty = straight lines: coefficients (1, Greville abscissae)
        xi = (t[1:-3] + t[2:-2] + t[3:-1]) / 3.0
        Q, _ = np.linalg.qr(np.column_stack([np.ones(K), xi]), mode="complete")
        U = Q[:, 2:]  # (K, K-2), orthonormal complement of the lines
        # S = U' Omega U is positive definite (the lines are removed); with S = L L',
        # c = U L^-T phi turns the penalty into ||phi||^2 (Cholesky: ~25x cheaper than eigh)
        L = cholesky(U.T @ Om @ U, lower=True)
        W = solve_triangular(L, U.T, lower=True).T
        MB = prep.detrend(B)
        My = prep.detrend(prep.y)
        G = W.T @ (MB.T @ MB) @ W
        mu, V = np.linalg.eigh(G)
        mu = np.maximum(mu, 0.0)
        self.beta = V.T @ (W.T @ (MB.T @ My))
        # The readings sit at the G targets, and the runs' lines take a line off the shape's
        # values there: the data determine G - 2 of the shape's K - 2 directions, and the K - G
        # others (two with a knot at every target) have mu = 0 exactly, in floating point a
        # roundoff left in G through W (3.8e-12 of the largest, and a beta of 3e-6, on the
        # random sweep's seed 25, where GCV's 1e-12 smoothing turned that into a 2.1 mm swing
        # between the targets of a 17 um shape). They are the lowest of the ascending mu; the
        # penalised optimum has no part in them at any lam.
        n_null = max(K - prep.n_targets, 0)
        mu[:n_null] = 0.0
        self.beta[:n_null] = 0.0
        self.yy = float(My @ My)
        self.mu, self.V, self.W, self.t = mu, V, W, t
        self.n, self.rank_lines = prep.n, 2 * prep.R
        self.prep = prep
        self.n_knots = br.size

    def edf(self, lam):
        lam = np.asarray(lam, float)[..., None]
        return np.sum(self.mu / (self.mu + lam), axis=-1)

    def rss(self, lam):
        lam = np.asarray(lam, float)[..., None]
        b2 = self.beta**2
        r = self.yy - np.sum(b2 * (self.mu + 2 * lam) / (self.mu + lam) ** 2, axis=-1)
        return np.maximum(r, 0.0)

    def gcv(self, log_lam, gamma=1.0):
        lam = 10.0 ** np.asarray(log_lam, float)
        dof = self.n - gamma * (self.edf(lam) + self.rank_lines)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = self.n * self.rss(lam) / dof**2
        return np.where(dof > 0.5, v, np.inf)

    def ubre(self, log_lam, sigma2: float):
        """Mallows' C_p / UBRE (Craven & Wahba 1979) at log10 lam with the noise variance sigma2
        (um^2) known: RSS + 2 sigma2 (tr H + set-up lines), the expected squared error up to a
        constant."""
        lam = 10.0 ** np.asarray(log_lam, float)
        return self.rss(lam) + 2.0 * sigma2 * (self.edf(lam) + self.rank_lines)

    def choose(self, gamma=1.0, known_noise_um: float | None = None) -> float:
        """The smoothing parameter: GCV's, or with ``known_noise_um`` UBRE's."""
        if known_noise_um is None:
            crit = lambda x: self.gcv(x, gamma)  # noqa: E731
        else:
            crit = lambda x: self.ubre(x, float(known_noise_um) ** 2)  # noqa: E731
        top = np.log10(max(self.mu.max(), 1e-300))
        grid = np.linspace(top - 12.0, top + 4.0, _GCV_GRID)
        g = crit(grid)
        i = int(np.argmin(g))
        if not np.isfinite(g[i]):
            return 10.0 ** grid[-1]
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        if hi > lo:
            # a bracket end where dof <= 0.5 has GCV = inf; Brent's parabola through it is nan and
            # falls back to golden section (its result is checked against the grid's below)
            with np.errstate(invalid="ignore", over="ignore"):
                r = minimize_scalar(lambda x: float(crit(x)), bounds=(lo, hi), method="bounded",
                                    options={"xatol": 1e-3})
            if r.fun <= g[i]:
                return 10.0 ** r.x
        return 10.0 ** grid[i]

    def shape(self, lam) -> PiecewisePoly:
        phi = self.V @ (self.beta / (self.mu + lam))
        c = self.W @ phi
        spl = BSpline(self.t, c, 3)
        pp = PiecewisePoly.from_bspline(spl)  # breaks in u
        span = self.prep.hi - self.prep.lo
        return PiecewisePoly(self.prep.lo + pp.breaks_mm * span, pp.coef_um)

    def noise(self, lam) -> float:
        dof = self.n - self.edf(lam) - self.rank_lines
        return float(np.sqrt(self.rss(lam) / dof)) if dof > 0 else float("nan")


@register_method("lsq")
def fit_lsq(prep: Prepared, *, max_segments: int = LSQ_MAX_SEGMENTS, gcv_gamma: float = 1.0,
            lam: float | None = None, known_noise_um: float | None = None) -> FitterOutput:
    """Penalised least-squares cubic spline (C2), all runs jointly, smoothing chosen by GCV.

    Model: ``e = f(p) + a_r + b_r p + noise`` with f a clamped cubic spline on knots at the
    quantiles of the distinct targets (one knot per target up to ``max_segments`` segments)
    and roughness penalty ``lam * int f''(u)^2 du`` (u = position scaled to [0, 1]) whose null
    space, straight lines, is exactly what the set-up lines make unidentifiable; the shape is
    restricted to the penalty's range space, so the joint problem is always well posed, across
    gaps and with uneven spacing. The penalised problem is diagonalised once (Demmler-Reinsch),
    after which RSS, tr H and GCV(lam) = n RSS / (n - gamma tr H)^2 (Craven & Wahba 1979) cost
    O(K) per lam; lam is chosen on a 16-decade grid then refined.

    Parameters
    ----------
    prep : Prepared
    max_segments : int
        Maximum number of spline segments (:data:`LSQ_MAX_SEGMENTS`).
    gcv_gamma : float
        GCV inflation factor; 1 is classical GCV, 1.4 (Kim & Gu 2004) smooths a little more.
    lam : float, optional
        Fixed smoothing parameter (skips GCV), in the internal scaling of the Demmler-Reinsch basis.
    known_noise_um : float, optional
        The readings' noise sd (um) where known from elsewhere: smoothing by UBRE (Mallows' C_p)
        instead of GCV. GCV needs the component's own residual to tell noise from form; read
        once at a few targets it cannot (:func:`fitting.machine.fit_machine` passes the noise
        pooled over the machine's other components then, :func:`fitting.machine._machine_noise_um`).

    Returns
    -------
    FitterOutput
        ``n_params`` = effective degrees of freedom of the shape (tr of its hat matrix);
        ``noise_um`` = ``sqrt(RSS / (n - tr H))``; info ``lambda``, ``edf``, ``gcv``.
    """
    prep.require("lsq", 4)
    core = _PSplineCore(prep, max_segments)
    lam_ = float(lam) if lam is not None else core.choose(gcv_gamma, known_noise_um)
    return FitterOutput(
        shape=core.shape(lam_),
        n_params=float(core.edf(lam_)),
        info={"lambda": lam_, "edf": float(core.edf(lam_)), "n_segments": core.n_knots - 1,
              "gcv": float(core.gcv(np.log10(lam_), gcv_gamma))},
        noise_um=core.noise(lam_),
    )


# ---------------------------------------------------------------------------------- bspline
#: The paper's default tolerance for δz(x), um (Feng et al. 2015, §2: "容许误差为9 µm").
BSPLINE_EPS_UM = 9.0
#: Number of local-maximum-curvature points of the initial model (paper: 2 end + 8 LMC = 10).
BSPLINE_N_LMC = 8
#: um -> mm, so that the chord length and curvature use one length unit.
_UM_TO_MM = 1e-3


def _target_averages(prep: Prepared, lines_mean, lines_slope):
    """Detrend every point by its run's line and average at each target: (x_mm, e_um)."""
    z = prep.y - lines_mean[prep.rid] - lines_slope[prep.rid] * prep.pc
    G = prep.n_targets
    e = np.bincount(prep.gid, weights=z, minlength=G) / np.bincount(prep.gid, minlength=G)
    return prep.centres_mm, e


def discrete_curvature(x_mm: np.ndarray, e_um: np.ndarray) -> np.ndarray:
    """Curvature (1/mm) of the polyline (x_mm, e_um * 1e-3 mm) at interior points.

    ``k_i = |e''| / (1 + e'^2)^(3/2)`` with the three-point non-uniform finite differences; the
    two end points get -inf (they are control points anyway).
    """
    e = e_um * _UM_TO_MM
    h0 = np.diff(x_mm)[:-1]
    h1 = np.diff(x_mm)[1:]
    s0 = np.diff(e)[:-1] / h0
    s1 = np.diff(e)[1:] / h1
    d2 = 2.0 * (s1 - s0) / (h0 + h1)
    d1 = (s0 * h1 + s1 * h0) / (h0 + h1)
    k = np.full(x_mm.size, -np.inf)
    k[1:-1] = np.abs(d2) / (1.0 + d1**2) ** 1.5
    return k


def initial_control_points(x_mm, e_um, n_lmc: int = BSPLINE_N_LMC) -> np.ndarray:
    """Indices of the paper's initial control points: both ends + the ``n_lmc`` local maxima of
    curvature (k_i > k_{i-1} and k_i > k_{i+1}) of largest k. If there are fewer local maxima,
    the remaining interior points of largest curvature fill up (the paper does not say; this
    keeps the initial model at ``min(n_lmc + 2, m)`` points)."""
    m = x_mm.size
    if m <= n_lmc + 2:
        return np.arange(m)
    k = discrete_curvature(x_mm, e_um)
    kp = np.concatenate([[-np.inf], k, [-np.inf]])
    lmc = np.flatnonzero((kp[1:-1] > kp[:-2]) & (kp[1:-1] > kp[2:]))
    lmc = lmc[np.argsort(-k[lmc], kind="stable")][:n_lmc]
    chosen = set(lmc.tolist()) | {0, m - 1}
    if len(chosen) < n_lmc + 2:
        for i in np.argsort(-k, kind="stable"):
            if len(chosen) >= n_lmc + 2:
                break
            chosen.add(int(i))
    return np.array(sorted(chosen))


def paper_bspline(x_mm: np.ndarray, e_um: np.ndarray, eps_um: float = BSPLINE_EPS_UM,
                  n_lmc: int = BSPLINE_N_LMC):
    """The seed paper's control-point procedure on one profile (x_mm increasing, e_um).

    Returns ``(spline, selected indices, initial count, max residual um, iterations)``. The
    spline is the cubic (order 4) B-spline *interpolating* the selected points (not-a-knot end
    conditions, knots at the selected parameters: de Boor's standard interpolant), parameter
    t = position (see :func:`fit_bspline` on chord length). Loop: if ``max_i |C(t_i) - P_i| <
    eps`` stop, else add the worst point and rebuild (paper eq. 2, Fig. 1).
    """
    sel = initial_control_points(x_mm, e_um, n_lmc)
    n0 = sel.size
    mask = np.zeros(x_mm.size, bool)
    mask[sel] = True
    it = 0
    while True:
        xs, es = x_mm[mask], e_um[mask]
        spl = make_interp_spline(xs, es, k=min(3, xs.size - 1))
        r = np.abs(spl(x_mm) - e_um)
        worst = int(np.argmax(r))
        if r[worst] < eps_um or mask.all():
            return spl, np.flatnonzero(mask), n0, float(r[worst]), it
        mask[worst] = True
        it += 1


@register_method("bspline")
def fit_bspline(prep: Prepared, *, eps_um: float = BSPLINE_EPS_UM, eps_rel: float | None = None,
                n_lmc: int = BSPLINE_N_LMC, max_segments: int = LSQ_MAX_SEGMENTS) -> FitterOutput:
    """The seed paper's B-spline model (Feng et al. 2015, §1.1, eqs. 1-2), as written.

    1. Several runs: the set-up lines are first estimated jointly with a smooth shape (the
       ``lsq`` joint fit), every point is detrended by its run's line and the points are averaged
       at each target (:data:`fitting.component.TARGET_TOL_MM`), giving the profile P_i the paper
       works on (it had one run per component). With one run this is exactly the paper's input
       (an interpolating spline commutes with adding a line).
    2. Initial control points: both end points + the ``n_lmc`` = 8 local maxima of curvature,
       ranked by curvature (k_i > k_{i-1} and k_i > k_{i+1}), 10 in all.
    3. C(t): the order-4 (cubic) B-spline interpolating the control points.
    4. While ``max_i |C(t_i) - P_i| >= eps_um`` add the worst point and rebuild.

    Chord length: the paper parameterises by the cumulative chord length of the points (x, e).
    It degenerates here: with x in mm and e in um taken as plain numbers, the profile's slope is
    de/dx ~ 0.01-0.03 um/mm (200 um over 14 m), so each chord sqrt(dx^2 + de^2) equals dx to a
    relative (de/dx)^2 / 2 ~ 1e-4; in one length unit the difference is ~1e-10. The parameter is
    therefore the position itself: t = x (mm), which also makes C(t) a function of position that
    can be evaluated at any commanded coordinate without inverting t(x).

    The paper's text can also be read as taking the selected points as the control polygon
    b_j; that curve would not pass through them and eq. 2 would not converge by adding points,
    so the interpolating reading is implemented.

    Parameters
    ----------
    eps_um : float
        Tolerance of eq. 2 (paper: 9 um for δz(x), whose P-V was 200 um).
    eps_rel : float, optional
        If given, the tolerance is ``eps_rel`` times the profile's straightness (P-V against its
        least-squares line) instead of ``eps_um``; the paper's ratio is 9/200 = 0.045. One
        absolute tolerance cannot suit components from 20 to 200 um.
    n_lmc : int
        Number of curvature maxima in the initial model.

    Returns
    -------
    FitterOutput
        ``n_params`` = number of control points - 2; info ``n_control_points``,
        ``n_initial_control_points``, ``control_positions_mm``, ``max_control_residual_um``,
        ``eps_um``, ``iterations``; ``noise_um`` from the joint ``lsq`` smoother.
    """
    prep.require("bspline", 4)
    core = _PSplineCore(prep, max_segments)
    lam = core.choose()
    f0 = core.shape(lam)(prep.p)
    ym, slope = prep.run_lines(prep.y - f0)
    x, e = _target_averages(prep, ym, slope)
    if eps_rel is not None:
        b, a = np.polyfit(x - x.mean(), e, 1)
        r = e - a - b * (x - x.mean())
        eps_um = float(eps_rel) * float(r.max() - r.min())
    spl, sel, n0, rmax, it = paper_bspline(x, e, eps_um, n_lmc)
    return FitterOutput(
        shape=PiecewisePoly.from_bspline(spl),
        n_params=float(max(sel.size - 2, 0)),
        info={"n_control_points": int(sel.size), "n_initial_control_points": int(n0),
              "control_positions_mm": x[sel].tolist(), "max_control_residual_um": rmax,
              "eps_um": float(eps_um), "iterations": int(it)},
        noise_um=core.noise(lam),
    )


# ---------------------------------------------------------------------------------- poly7
#: Pieces used to store a polynomial as a piecewise polynomial (exact; keeps each piece's
#: power-basis coefficients well conditioned).
_POLY_PIECES = 8


@register_method("poly7")
def fit_poly7(prep: Prepared, *, degree: int = 7) -> FitterOutput:
    """The paper's 7th-order polynomial, least squares over all runs jointly.

    Basis: Legendre polynomials P_2..P_degree of the position scaled to [-1, 1] (P_0, P_1 are the
    straight line the set-up lines make unidentifiable), well conditioned for any travel and
    origin. Stored exactly as a piecewise polynomial of 8 equal pieces.
    """
    prep.require("poly7", degree + 1)
    span = prep.hi - prep.lo
    s = 2.0 * (prep.p - prep.lo) / span - 1.0
    L = np.polynomial.legendre.legvander(s, degree)[:, 2:]
    A = prep.detrend(L)
    c, *_ = np.linalg.lstsq(A, prep.detrend(prep.y), rcond=None)
    leg = Legendre(np.concatenate([[0.0, 0.0], c]), domain=[prep.lo, prep.hi])
    br = np.linspace(prep.lo, prep.hi, _POLY_PIECES + 1)
    coef = np.zeros((_POLY_PIECES, degree + 1))
    for i in range(_POLY_PIECES):
        pc = leg.convert(kind=Polynomial, domain=[br[i], br[i + 1]], window=[0.0, 1.0]).coef
        coef[i, degree + 1 - pc.size:] = pc[::-1]
    return FitterOutput(shape=PiecewisePoly(br, coef), n_params=float(degree - 1),
                        info={"degree": int(degree)})


# ---------------------------------------------------------------------------------- linear
@register_method("linear")
def fit_linear(prep: Prepared) -> FitterOutput:
    """Piecewise-linear interpolation of the target values, set-up lines jointly.

    Model ``e = f_g + a_r + b_r p`` with one value f_g per target g: the exact joint least
    squares, solved by profiling f out (within-target demeaning), so the per-run lines cost a
    2R-parameter problem; f_g is then the target mean of the detrended points, and f the
    polyline through (target, f_g) — the paper's "斜线插补" comparison. When the runs do not
    share enough targets for their lines to be identifiable in this model (rank of the profiled
    problem below 2R - 2, e.g. runs on interleaved target sets), the lines come from the joint
    ``lsq`` fit instead (``stats['setup_lines_from']``).
    """
    prep.require("linear", 2)
    G = prep.n_targets
    cnt = np.bincount(prep.gid, minlength=G)

    def demean(Y):
        if Y.ndim == 1:
            return Y - (np.bincount(prep.gid, weights=Y, minlength=G) / cnt)[prep.gid]
        return np.column_stack([demean(Y[:, j]) for j in range(Y.shape[1])])

    Z = np.zeros((prep.n, 2 * prep.R))
    Z[np.arange(prep.n), 2 * prep.rid] = 1.0
    Z[np.arange(prep.n), 2 * prep.rid + 1] = prep.pc
    DZ = demean(Z)
    g, _, rank, _ = np.linalg.lstsq(DZ, demean(prep.y), rcond=None)
    if rank == 2 * prep.R - 2:  # runs tied together by shared targets: exact joint LS
        z = prep.y - Z @ g
        source = "joint"
    else:  # runs share too few targets to fix their lines (e.g. interleaved target sets):
        # take the lines from the joint smooth fit, as for 'bspline'
        core = _PSplineCore(prep)
        f0 = core.shape(core.choose())(prep.p)
        ym, slope = prep.run_lines(prep.y - f0)
        z = prep.y - ym[prep.rid] - slope[prep.rid] * prep.pc
        source = "lsq"
    f = np.bincount(prep.gid, weights=z, minlength=G) / cnt
    return FitterOutput(shape=PiecewisePoly.linear_interpolant(prep.centres_mm, f),
                        n_params=float(G - 2), info={"setup_lines_from": source})
