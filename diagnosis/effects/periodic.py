"""Periodic error along a moving axis: ΔQ += A sin(2π p / period + phase) (DESIGN).

Search (per component, on its straightness runs): a generalised Lomb-Scargle periodogram
(Lomb 1976, Scargle 1982; floating mean and trend: Zechmeister & Kürster 2009) in which the
"trend" is the component's whole penalised straightness spline and the run set-up lines, so a
sinusoid only counts for what the smooth shape cannot carry. For every trial frequency the
shape's smoothing parameter is re-chosen by GCV *with* the sinusoid in the model (the GCV choice is what the extended model uses; the *test* compares each model
at its own BIC-best lam over one grid, so that a change of smoothing alone earns nothing): a straightness
spline can follow a sinusoid sampled at the same targets in every run, but only by spending many
effective degrees of freedom, which the sinusoid does with three (a, b, period); BIC then
decides between the two explanations. The cost per (frequency, lam) is O(K) in the
Demmler-Reinsch basis of the shape.

Frequencies: from 6/L (:data:`MAX_PERIOD_TRAVEL_FRAC`, L the travel) to 1/(2.5 h) (h the mean
target spacing, :func:`targets_per_pass`): ISO
230-2 recommends uneven target spacing precisely so that periods near the spacing do not alias
onto long ones; 2.5 spacings keeps ~2.5 samples per period in every run. The grid oversamples
the natural resolution 1/L by :data:`OVERSAMPLE`; the number of independent frequencies
(f_max - f_min) L is the look-elsewhere multiplicity of the test (Horne & Baliunas 1986).

Second opinion (:func:`_joint_test`): the same comparison by the marginal likelihood of the
penalised spline read as a Gaussian random effect (the smoothing spline's Bayesian form, Wahba
1978; Ruppert, Wand & Carroll 2003 §4.9): ``-2 log L = n log(Q / n) + log det(G + P) - log det P``
(Q the penalised RSS, G, P the shapes' Gram and penalty blocks), each model at its own ML-best
smoothing over the joint grid, the sinusoid's (a, b, period) charged log n each. Edf-BIC charges the
shape log n per effective degree of freedom whatever the coefficients; the marginal likelihood
charges it for how improbable its coefficients are under the roughness prior the data set. A
candidate is accepted only if both favour the sinusoid: on simulated clean components a free
sinusoid re-describing a few of the shape's local bumps (e.g. 1773 mm on a 13 m axis) passes the
BIC test by ~1 unit and loses the marginal one by ~16, while true periodic errors win both.

Both tests are also run with a stiffer roughness prior (:data:`ROUGHNESS_KAPPAS`) for both models:
the curvature penalty alone lets a shape with large long waves follow a sinusoid a few cycles
shorter almost for free.

Uncertainty: from the final joint model with the period's derivative column appended
(linearised, :attr:`Candidate.nonlinear`), at the component's GCV smoothing (the scan's,
:attr:`Candidate.covariance_lam`; the model's BIC smoothing is stiffer and leaves the sinusoid
too little shape to trade with, diagnosis.core._covariance): the period's sd is its variance
given every other column, the straightness shape (as a random effect) included. The
white-noise frequency error sigma_f = sqrt(6 / N) sigma / (π A T) (Montgomery & O'Donoghue
1999) leaves out the shape, which at periods of a few target spacings trades with the sinusoid:
on the simulated cases it gave sds up to 5 times smaller and 14 of 18 periods within 2 sd (this
one: 16 of 18).
"""

from __future__ import annotations

import numpy as np

from ..data import COMPONENTS
from ..joint import BlockPenaltyPath, cross_rows
from ..nufft import GridSums
from ..terms import PeriodicTerm
from .base import Candidate, Context, axis_index, columns_of

#: Shortest period searched, in mean target spacings (see module docstring).
MIN_PERIOD_SPACINGS = 2.5
#: Longest period searched, as a fraction of the travel: at least 5 cycles over the travel.
#: Waves of fewer cycles are form error of the guideway as far as one campaign can tell (its runs
#: share their targets, ISO 230-2): the straightness spline carries them (it passes ~90 % of
#: their amplitude, :data:`MAX_SHAPE_GAIN`), and a free sinusoid of 3-4 cycles re-describes the
#: shape's own bows and waves with fewer degrees of freedom (~7 % of simulated clean machines at
#: a L/2 bound; at L/4, 2 of 10 clean machines whose form carries a 2.5-4 cycle wave, written by
#: tests/foreign_tool.py). 5 cycles keep periods of 3-4 mean target spacings on axes with 21
#: targets or more (4 spacings = L/5), with no false periodic error on 20 simulated and 20
#: foreign clean machines; drive and scale periodic errors (screw pitch, rack, pinion) have many
#: cycles over the travel.
MAX_PERIOD_TRAVEL_FRAC = 1.0 / 5.0
#: Fewest targets per pass that leave periods to search: 2.5 spacings L / (n - 1) must be shorter
#: than MAX_PERIOD_TRAVEL_FRAC x L, i.e. n - 1 > 12.5 (14 targets).
MIN_TARGETS_PER_PASS = int(np.floor(MIN_PERIOD_SPACINGS / MAX_PERIOD_TRAVEL_FRAC)) + 2
#: Screen: a frequency is a periodic-error candidate only where the component's penalised
#: straightness spline (at the smoothing that is BIC-best with the sinusoid in the model) passes
#: at most this fraction of a sinusoid's amplitude. Where it passes more, the residual a sinusoid
#: could explain beyond the shape is < 5 % of its amplitude (0.1 um for a 2 um error, a fraction of
#: any interferometer noise): such waves (a few cycles over the travel) are the shape's own low
#: harmonics, form error of the guideway, and a free sinusoid would only re-describe them. The
#: candidate's frequency is the best that passes on the fine grid around the coarse scan's peaks
#: (:data:`REFINE_PEAKS`): on the coarse grid a strong error screens out its own neighbours.
MAX_SHAPE_GAIN = 0.95
#: ... unless what the shape leaves of the fitted sinusoid is itself far above the noise: RMS per
#: row over this many noise sigmas. The 5 % above is "a fraction of the noise" only for errors
#: near the 2 um floor at 0.5-1 um noise. With a 0.05-0.15 um noise, or a 13 um error on an axis
#: of 21 targets (where the shape carries 98 % of it on the straightness runs and the diagonals
#: tell the two apart), the remainder is 2.6-8.4 sigma per row, and the error was never tested:
#: 3 of 12 of the other tool's low-noise campaigns missed theirs (now 1, at 2.6 sigma). The false
#: candidates the screen is there for (simulated form error re-described: 4 in 180 machines
#: without it, shape gains 0.96-0.98) leave 0.9-1.7 sigma; 3 keeps a margin of ~2 over them.
SCREEN_NOISE_SIGMAS = 3.0
#: Components whose periodogram screen is best are then tested in the joint model (all runs,
#: diagonals included, each model at its own BIC-best smoothing): this many per step.
JOINT_TESTS = 3
#: Smoothing parameters of the joint test: log10 offsets from the current (GCV) lam of the
#: component. BIC's optimum lies above GCV's (its log n per edf exceeds GCV's ~2): on simulated
#: machines 0.5-3 decades above, with and without a sinusoid; half-decade steps, with margin.
JOINT_LAM_LOG10_OFFSETS = np.arange(-1.0, 4.01, 0.5)
#: Roughness priors of the joint test: penalty ``Omega_2 + kappa Omega_3`` (curvature plus third
#: differences, :func:`_third_difference_penalty`) for each kappa here, each model at its own best
#: (kappa, lam). kappa = 0 is the straightness model's own prior (spectrum ~ f^-4); at 30 the
#: prior falls like f^-6 above ~0.2 of the knot frequency, so a form made of long waves (tens of
#: um at 2-4 cycles) no longer lends a 5-7 cycle sinusoid the prior room to hide in: on another
#: tool's campaign (tests/foreign_tool.py) 20 of 20 such periodic errors found instead of 16, no
#: false one on 20 + 20 clean machines; 10 and 100 do as well, 1000 too stiff (17 of 20).
ROUGHNESS_KAPPAS = (0.0, 30.0)
#: Frequency grid oversampling relative to the natural resolution 1/L (VanderPlas 2018 uses 5-10).
OVERSAMPLE = 5
#: Smoothing parameters tried with each sinusoid: log10 offsets from the current lam.
LAM_LOG10_OFFSETS = np.linspace(-1.0, 6.0, 36)
#: Fine search around the best coarse frequency: points across +-1 coarse step.
REFINE_POINTS = 41


def targets_per_pass(meas, rows: np.ndarray) -> int:
    """Targets of a component's straightness runs (``rows`` (n,) bool): the most points one pass
    visits, since a pass of an ISO 230-2 run takes each target once. A run may repeat its
    bidirectional cycle (ISO 230-2 measures five), and each cycle starts again at the first
    target (:attr:`diagnosis.data.Measurements.cycle`). Counting distinct positions instead
    would count a scatter of recorded positions around each target (a file with actual rather
    than commanded positions) as targets, and the search would go below the real spacing, where
    a period aliases onto a long wave."""
    idx = np.flatnonzero(rows)
    if not idx.size:
        return 0
    key = meas.run[idx] * 2 + (meas.travel[idx] == "forward")
    passes = np.zeros(2 * meas.R, dtype=np.int64)
    np.maximum.at(passes, key, meas.cycle[idx] + 1)
    points = np.bincount(key, minlength=2 * meas.R)
    has = points > 0
    return int(np.max(np.ceil(points[has] / passes[has])))


def _grid(freqs: np.ndarray) -> tuple[float, float]:
    """``(f0, df)`` of the evenly spaced grid ``freqs`` (F,), 1/mm (the scan's and its
    refinements'); an uneven grid is refused."""
    df = float(freqs[1] - freqs[0]) if freqs.size > 1 else 0.0
    if freqs.size > 2 and not np.allclose(np.diff(freqs), df, rtol=1e-9, atol=0.0):
        raise ValueError("the periodic scan's frequencies must be evenly spaced")
    return float(freqs[0]), df


def _sin_cos(z: np.ndarray) -> np.ndarray:
    """(..., 2) sin | cos parts of sums of exp(2πi p f) ``z`` (...)."""
    return np.stack([z.imag, z.real], axis=-1)


def _design(ctx: Context, sb, p_mm, freqs):
    """State-independent part of the scan: Gram blocks of the projected sin/cos columns of every
    frequency on the component's rows and their products with the shape's Demmler-Reinsch basis.

    ``p_mm`` (r,) positions of the component's rows, ``freqs`` (F,) evenly spaced, 1/mm.
    Returns ``(XtX (F, 2, 2), C (K, F, 2), CC (K, F, 2, 2), sums)``, ``sums`` the
    :class:`diagnosis.nufft.GridSums` of the rows at ``freqs`` (:func:`_cross` takes it).

    No (rows, frequencies) array is formed: with P = W (I - V V') the rows' projection
    (:meth:`diagnosis.data.Measurements.nuisance_basis`, W the rows' weights, constant per run)
    and S the raw sin/cos columns, every block is a sum of exponentials over the rows:

    - ``C = Atil' P S = (W Atil)' S``: Atil already lies in P's range, so ``P' Atil = W Atil``;
    - ``X'X = S' W^2 S - (V' W S)' (V' W S)``, with ``S' W^2 S`` from the sums of
      ``w^2 exp(2πi p 2f)`` (sin^2 = (1 - cos 2θ) / 2, sin cos = sin 2θ / 2).

    Each is a non-uniform FFT (:mod:`diagnosis.nufft`), O(r + F log F) per weight vector instead of
    O(r F): 6 000 rows x 3 000 frequencies took 2.4 s per component formed directly.
    """
    m = ctx.meas
    F = freqs.size
    f0, df = _grid(freqs)
    idx = np.flatnonzero(sb.rows)  # whole runs (straightness runs of the component)
    w = m.row_weight[idx]
    sums = GridSums(p_mm, f0, df, F)
    C = _sin_cos(sums(w[:, None] * sb.dr.Atil)).transpose(1, 0, 2)  # (K, F, 2)
    z2 = GridSums(p_mm, 2.0 * f0, 2.0 * df, F)(w**2)  # (F,) sum w^2 exp(2πi p 2f)
    ww = float(w @ w)
    XtX = 0.5 * np.stack([np.stack([ww - z2.real, z2.imag], axis=1),
                          np.stack([z2.imag, ww + z2.real], axis=1)], axis=1)  # (F, 2, 2)
    Xv = _sin_cos(sums(w[:, None] * m.nuisance_basis(idx)))  # (F, q, 2)
    XtX -= np.einsum("fqi,fqj->fij", Xv, Xv)
    CC = C[:, :, :, None] * C[:, :, None, :]
    return XtX, C, CC, sums


def _cross(sums, y_c) -> np.ndarray:
    """(F, 2) products of the projected sin/cos columns with ``y_c`` (r,), at the frequencies
    of ``sums`` (:class:`diagnosis.nufft.GridSums` of the rows). ``y_c`` is itself projected
    (run means and set-up lines removed) and the projection is orthogonal, so
    ``(P S)' y_c = S' P y_c = S' y_c``: the raw columns serve (with weighted rows, W P S with W
    constant per run, pass ``W y_c``: ``(W P S)' y_c = S' W y_c``)."""
    return _sin_cos(sums(y_c))


def _scan(ctx: Context, sb, y_c, p_mm, freqs, lam0, design=None):
    """BIC (inf where the shape carries the sinusoid itself, :data:`MAX_SHAPE_GAIN`), edf and
    lam of GCV's choice, and the BIC before that screen, for every frequency (vectorised)."""
    dr = sb.dr
    n_eff = dr.n_eff
    XtX, C, CC, sums = design if design is not None else _design(ctx, sb, p_mm, freqs)
    K, F, _ = C.shape
    Xty = _cross(sums, y_c * ctx.meas.row_weight[sb.rows])
    ay = dr.Atil.T @ y_c
    yy = float(y_c @ y_c)
    lam = lam0 * 10.0 ** LAM_LOG10_OFFSETS
    L = lam.size
    w = dr.mu[None, :] / (dr.mu[None, :] + lam[:, None])  # (L, K)
    w2 = w * (2 - w)
    CCf = CC.reshape(K, F * 4)
    WCC = (w @ CCf).reshape(L, F, 2, 2).transpose(1, 0, 2, 3)  # (F, L, 2, 2) X' S_lam X
    W2CC = (w2 @ CCf).reshape(L, F, 2, 2).transpose(1, 0, 2, 3)
    XQX = XtX[:, None] - WCC
    XQ2X = XtX[:, None] - W2CC
    Cf = C.reshape(K, F * 2)
    XQy = Xty[:, None] - ((w * ay[None, :]) @ Cf).reshape(L, F, 2).transpose(1, 0, 2)
    XQX = XQX + np.eye(2) * 1e-12 * np.trace(XtX, axis1=1, axis2=2)[:, None, None, None]
    # XQX is symmetric 2 x 2: its inverse in closed form, (F, L, 2, 2)
    a, b, d = XQX[..., 0, 0], XQX[..., 0, 1], XQX[..., 1, 1]
    inv = np.stack([np.stack([d, -b], axis=-1), np.stack([-b, a], axis=-1)], axis=-2) / (a * d - b * b)[..., None, None]
    beta = np.einsum("flij,flj->fli", inv, XQy)  # (F, L, 2)
    rr = yy - 2 * np.einsum("fli,fi->fl", beta, Xty) + np.einsum("fli,fij,flj->fl", beta, XtX, beta)
    # ||w2^(1/2) (ay - C beta)||^2 over the shape's K directions, expanded so that no (F, L, K)
    # array is formed: sum w2 ay^2 - 2 beta' (C' w2 ay) + beta' (C' w2 C) beta
    u = ((w2 * ay[None, :]) @ Cf).reshape(L, F, 2).transpose(1, 0, 2)  # (F, L, 2)
    shape_rss = (w2 @ ay**2)[None, :] - 2 * np.einsum("fli,fli->fl", beta, u) + np.einsum("fli,flij,flj->fl", beta, W2CC, beta)
    rss = np.maximum(rr - shape_rss, 1e-300)
    edf = w.sum(axis=1)[None, :] + np.einsum("flij,flji->fl", inv, XQ2X)
    dof = n_eff - edf
    gcv = np.where(dof > 0.5, n_eff * rss / np.maximum(dof, 1e-9) ** 2, np.inf)
    j = np.argmin(gcv, axis=1)  # lam for prediction: GCV
    f_idx = np.arange(F)
    bic_all = n_eff * np.log(rss / n_eff) + np.log(n_eff) * (edf + 1.0)  # +1: the period
    jb = np.argmin(bic_all, axis=1)
    bic = bic_all[f_idx, jb]  # the screen: each model at its own BIC-best lam
    # the shape's own gain at f: fraction of the sinusoid's (projected) energy that the
    # penalised spline at the BIC-best lam with the sinusoid reproduces, ||S X||^2 / ||X||^2
    energy = np.trace(XtX, axis1=1, axis2=2)  # ||X||^2 of sin + cos: a unit sinusoid's, times 2
    pass2 = np.einsum("fk,kfi->f", w[jb] ** 2, C**2) / energy
    # what the shape cannot carry of the fitted sinusoid, RMS per row, against the noise
    amp2 = np.sum(beta[f_idx, jb] ** 2, axis=1)
    left_rms = np.sqrt(np.maximum(1.0 - pass2, 0.0) * amp2 * energy / 2.0 / max(y_c.size, 1))
    sigma = np.sqrt(rss[f_idx, jb] / np.maximum(n_eff - edf[f_idx, jb], 1.0))
    carried = (np.sqrt(pass2) > MAX_SHAPE_GAIN) & (left_rms < SCREEN_NOISE_SIGMAS * sigma)
    screened = np.where(carried, np.inf, bic)
    return screened, edf[f_idx, j], lam[j], bic


#: Peaks of the coarse scan refined on the fine grid: the best screened frequency and this many
#: lowest local minima of the BIC before the screen. A strong periodic error is screened out at
#: the coarse frequencies next to its own: 1/(2 OVERSAMPLE L) off, its phase drifts by up to 0.1
#: cycle over the travel, the shape must carry the remainder (~18 % of the amplitude, 1.5 um for
#: 8 um), and the smoothing that is BIC-best there passes >95 % of the sinusoid. Refined, the
#: frequency is within 1/40 of that and the screen sees the sinusoid's own smoothing (an 8 um
#: error at 3.4 spacings: 0.44 of it passed, where the coarse neighbours passed 0.96-0.98).
REFINE_PEAKS = 3


def _peaks(screened: np.ndarray, raw: np.ndarray) -> list[int]:
    """Coarse-grid indices to refine: argmin of ``screened`` (if finite) and the
    :data:`REFINE_PEAKS` lowest local minima of ``raw`` (both (F,))."""
    lo = np.r_[True, raw[1:] <= raw[:-1]] & np.r_[raw[:-1] <= raw[1:], True]
    minima = np.flatnonzero(lo)
    out = [int(i) for i in minima[np.argsort(raw[minima], kind="stable")][:REFINE_PEAKS]]
    i = int(np.argmin(screened))
    if np.isfinite(screened[i]) and i not in out:
        out.insert(0, i)
    return out


def _bic0(dr, lam0) -> float:
    """BIC of the shape alone, minimised over the same lam grid as the scan."""
    lam = lam0 * 10.0 ** LAM_LOG10_OFFSETS
    rss, edf = np.maximum(dr.rss(lam), 1e-300), dr.edf(lam)
    return float(np.min(dr.n_eff * np.log(rss / dr.n_eff) + np.log(dr.n_eff) * edf))


def _third_difference_penalty(sb) -> np.ndarray:
    """(k, k) third-difference penalty of the component's B-spline coefficients in its line-free
    basis (P-spline of order 3, Eilers & Marx 1996), scaled to the trace of its curvature
    penalty so that the same smoothing grid serves both."""
    T = sb.spline.T
    D3 = np.diff(np.eye(T.shape[0]), n=3, axis=0) @ T
    O3 = D3.T @ D3
    return O3 * (np.trace(sb.omega) / np.trace(O3))


def _joint_test(ctx: Context, cand: Candidate) -> None:
    """Replace the screen's BIC gain of ``cand`` by the joint model's: every run (diagonals see
    the component at positions between its straightness targets, where a spline through the
    targets and a sinusoid differ), the model without and with the sinusoid each at its own
    BIC-best smoothing of the component over :data:`JOINT_LAM_LOG10_OFFSETS` (a change of
    smoothing alone earns nothing). Sets ``fixed_delta_bic`` and ``lam_update``; ``fixed_delta_bic``
    is -inf unless the marginal likelihood (module docstring) also favours the sinusoid (its gain
    in BIC units is ``evidence["marginal_delta_bic"]``). Only the component's penalty changes
    along the scan: each (prior, lam) costs k x k operations on its block, the other columns
    profiled out once (:class:`diagnosis.joint.BlockPenaltyPath`)."""
    st = ctx.state
    comp = cand.place["component"]
    idx, E = cand.projected(ctx.meas)
    n = st.n_eff
    log_n = np.log(n)
    sb = ctx.shape_of(comp)
    k_c = sb.spline.k
    best0 = best1 = np.inf
    ml0 = ml1 = np.inf
    lam_best = None
    O3 = _third_difference_penalty(sb)
    C_e = cross_rows(st.Xp, idx, E)  # (p, k): the same at every penalty
    path = BlockPenaltyPath(st, sb.cols, E, idx, C_e)
    for kappa in ROUGHNESS_KAPPAS:
        O = sb.omega + kappa * O3
        at_prior = path.prior(O)
        for off in JOINT_LAM_LOG10_OFFSETS:
            lam = ctx.lam[comp] * 10.0**off
            pt = at_prior.at(lam)
            best0 = min(best0, pt.bic0)
            b1 = pt.bic1 + log_n * cand.extra_params
            if b1 < best1:
                best1 = b1
            if kappa == 0.0 and (lam_best is None or b1 < lam_best[0]):
                lam_best = (b1, lam)
            # marginal likelihood of the shapes as Gaussian random effects (see module docstring)
            ld = pt.logdet_base - k_c * np.log(lam) - at_prior.logdet_omega
            ml0 = min(ml0, n * np.log(pt.q0 / n) + ld)
            ml1 = min(ml1, n * np.log(pt.q1 / n) + ld + log_n * (E.shape[1] + cand.extra_params))
    lam_best = lam_best[1]
    cand.fixed_delta_bic = float(best0 - best1)
    cand.evidence["bic_delta_before_marginal"] = cand.fixed_delta_bic
    cand.evidence["marginal_delta_bic"] = float(ml0 - ml1)
    if ml0 - ml1 <= 0.0:
        cand.fixed_delta_bic = -np.inf
    cand.lam_update = {comp: float(lam_best)}
    # the shape's own gain at the sinusoid's frequency with the smoothing chosen with it
    w = sb.dr.mu / (sb.dr.mu + lam_best)
    design = _design(ctx, sb, ctx.meas.pos_mm[sb.rows, axis_index(comp[0])], np.array([1.0 / cand.evidence["period_mm"]]))
    XtX, C, _, _ = design
    gain = float(np.sqrt(np.einsum("k,kfi->", w**2, C**2) / np.trace(XtX[0])))
    cand.evidence["shape_gain"] = gain
    cand.evidence["joint_lam_log10_offset"] = float(np.log10(lam_best / ctx.lam[comp]))
    cand.evidence["joint_delta_bic"] = cand.fixed_delta_bic


class PeriodicEffect:
    name = "periodic"
    needs = f"straightness runs with at least {MIN_TARGETS_PER_PASS} targets per pass"

    def candidates(self, ctx: Context) -> list[Candidate]:
        m = ctx.meas
        st = ctx.state
        out = []
        for comp in COMPONENTS:
            sb = ctx.shape_of(comp)
            if sb is None:
                continue
            rows = sb.rows
            p = m.pos_mm[rows, axis_index(comp[0])]
            L = float(p.max() - p.min())
            n_t = targets_per_pass(m, rows)
            if n_t < MIN_TARGETS_PER_PASS:
                continue
            h = L / (n_t - 1)
            f_lo, f_hi = 1.0 / (MAX_PERIOD_TRAVEL_FRAC * L), 1.0 / (MIN_PERIOD_SPACINGS * h)
            if f_hi <= f_lo:
                continue
            # data of the component's rows without everything but its own shape
            other = np.ones(st.p, dtype=bool)
            other[sb.cols] = False
            y_c = st.yp[rows] - st.Xp[rows][:, other] @ st.theta[other]
            sb.dr.set_y(y_c)
            lam0 = ctx.lam[comp]
            edf0 = float(sb.dr.edf(lam0))
            bic0 = _bic0(sb.dr, lam0)
            df = 1.0 / (OVERSAMPLE * L)
            freqs = np.arange(f_lo, f_hi + 0.5 * df, df)
            design = ctx.memo(("periodic", comp), lambda: _design(ctx, sb, p, freqs))
            bic, _, _, raw = _scan(ctx, sb, y_c, p, freqs, lam0, design)
            best = None  # (screened BIC, frequency, edf, lam) of the best refined peak
            for i in _peaks(bic, raw):
                fine = np.linspace(freqs[i] - df, freqs[i] + df, REFINE_POINTS)
                fine = fine[(fine >= f_lo) & (fine <= f_hi)]
                fine_design = ctx.memo(("periodic", comp, i), lambda: _design(ctx, sb, p, fine))
                bic_f, edf_f, lam_f, _ = _scan(ctx, sb, y_c, p, fine, lam0, fine_design)
                k = int(np.argmin(bic_f))
                if best is None or bic_f[k] < best[0]:
                    best = (float(bic_f[k]), float(fine[k]), float(edf_f[k]), float(lam_f[k]))
            bic2, f_best, edf2, lam_best = best
            period = 1.0 / f_best
            n_indep = max((f_hi - f_lo) * L, 1.0)
            term0 = PeriodicTerm(comp, period, [0.0, 0.0])
            X = columns_of(term0, ctx)

            def summarize(theta, cov, period=period):
                a, b = float(theta[0]), float(theta[1])
                amp = float(np.hypot(a, b))
                g = np.array([a, b]) / max(amp, 1e-300)
                se_amp = float(np.sqrt(max(g @ cov[:2, :2] @ g, 0.0)))
                return ({"period_mm": period, "amplitude_um": amp, "phase_rad": float(np.arctan2(b, a))},
                        {"period_mm": float(np.sqrt(max(cov[2, 2], 0.0))), "amplitude_um": se_amp}, {})

            def nonlinear(theta, comp=comp, period=period):
                d = PeriodicTerm(comp, period, theta).period_derivative(m.pos_mm)
                return np.einsum("ni,ni->n", m.u, d)[:, None]

            ev = {"period_mm": period, "search_delta_bic": float(bic0 - bic2), "independent_frequencies": float(n_indep),
                  "period_range_mm": [1.0 / f_hi, 1.0 / f_lo], "shape_edf_before": edf0,
                  "shape_edf_after": edf2 - 2.0}
            if not np.isfinite(bic2):
                continue  # every frequency is one the shape carries itself
            out.append(Candidate("periodic", {"component": comp}, X,
                                 term=lambda th, comp=comp, period=period: PeriodicTerm(comp, period, th),
                                 summarize=summarize, n_tests=n_indep, lam_update={comp: lam_best},
                                 covariance_lam={comp: lam_best},
                                 evidence=ev, variant=f"period {period:.1f} mm", extra_params=1.0, nonlinear=nonlinear,
                                 fixed_delta_bic=float(bic0 - bic2),
                                 # the coarse scan, for the report's figure: BIC gain of a sinusoid
                                 # over the shape alone at each period, and where the shape carries it
                                 plot={"period_mm": 1.0 / freqs, "delta_bic": bic0 - raw,
                                       "carried": ~np.isfinite(bic)}))
        # the decision: the best screened components in the joint model
        out.sort(key=lambda c: -c.fixed_delta_bic)
        for c in out[:JOINT_TESTS]:
            _joint_test(ctx, c)
        for c in out[JOINT_TESTS:]:
            c.fixed_delta_bic = -np.inf
        return out
