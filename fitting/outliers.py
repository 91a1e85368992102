"""Isolated reading errors: points that disagree with the same run's other passes at one target.

A laser reading can be wrong at one point (the beam cut by a passing hand or a chip, an optic
knocked, the air sensor's update mid-reading) while the rest of the run is good. Such a point
is many noise standard deviations off, and a least-squares model of any kind bends toward it:
readings 9 and 19 um off in two of the six runs of a component bent its fitted shape by 0.85 um
(``fit_machine``, the test campaign of tests/test_foreign_data.py), and in the closed loop a term
that can follow one run alone (an Abbe shape seen only by the run at the other offset) took them
as an effect of 10.8 urad (the other tool's campaigns with three such readings: false Abbe
terms on 3 of 48 machines).

Every machine error in the contract's vocabulary is the same at a target in every pass of a run
but for a constant (reversal) and a slow change in time (drift, warm-up: a line along the pass).
So a point is tested against the other passes of its own run at the same target, and nowhere
else:

1. passes: rows of one ``travel`` of a run in time order, split where the position steps back
   by more than half the pass's span (ISO 230-2's repeated cycles in one set-up);
2. targets: the points of the run's fullest pass; a point of another pass is at the nearest of
   them if within :data:`TARGET_TOL_FRAC` of that target's distance to its neighbours; only
   targets that two or more passes visit are tested;
3. deviation: the point less the median of the other passes' points at its target, less its
   pass's own line in s (started at the pass's median, then least squares over the rows within
   :data:`FIT_CUT_Z`); then once more with each target's worst flagged point left out of the
   others' medians (with three passes a wrong reading moves the other two's medians by half
   its size);
4. scale: 1.4826 x the median absolute deviation over the runs of the row's group (runs of one
   instrument), or where its noise grows along the travel (turbulence over a longer beam) the
   group's profile along it where larger, or its own run's shrunk toward the group's where
   larger (runs of unlike noise, empirical Bayes), or over its own run where that is
   significantly larger (a noisier run); never a run's own when smaller, so that a run whose
   few points happen to agree is not held to a scale below the instrument's; with the rounding
   of a difference of two values (step^2 / 6) added in quadrature, since a MAD of values that
   mostly agree to the digit is 0 (a file written to 1 um from a 0.3 um laser had false flags on
   94 of 100 clean machines without it);
5. flagged: |deviation| / scale above the two-sided Bonferroni bound for the points tested at a
   family-wise rate :data:`ALPHA` (5.3 for 8 000 points), each deviation over its scale at its
   pass line's leverage (a row left out of the line deviates from it by more than the rows that
   drew it): no flag on 600 simulated clean machines, 1.5 % of them where runs differ in noise
   (:data:`ALPHA`).

With two passes both points of a target deviate by their whole difference: the screen cannot
tell which reading is wrong and flags both (one target of one run is lost). With three or more,
only the odd one. Runs measured once at their targets (one pass) are not tested here: across
runs the differences are the effects themselves (a load's support point one target wide between
the cutting and the no-load runs, an Abbe error's bump between two offsets), and a screen there
would take their evidence away. :func:`isolated_readings` tests them instead, against their
neighbours in a model's residual, where an effect is smooth or shared by the runs of its kind and
a reading error is neither. A run where more than :data:`MAX_RUN_SHARE` of its tested points
would be flagged is not a run with a reading error but one whose passes differ in a way the
screen does not model: nothing in it is flagged and it is listed in ``not_isolated_runs``. A run
keeps at least :data:`MIN_POINTS_LEFT` points.

The same passes and targets give each instrument group's noise, with no model
(:func:`repeatability`), from which the diagnosis weights its rows (diagnosis.noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.stats import f as fdist, norm

__all__ = ["OutlierScreen", "screen_outliers", "isolated_readings", "Repeatability", "repeatability", "split_passes",
           "pass_index",
           "rounding_step", "ALPHA", "TARGET_TOL_FRAC", "MAX_RUN_SHARE"]

#: Family-wise rate of the Bonferroni bound. Measured on clean machines (Gaussian noise, 200
#: each, tests/test_outliers.py): no flag with 2, 3 or 10 passes per run; 1.5 % with runs of
#: unlike noise (0.2-0.8 um) in one group, whose scales are estimated. Before deviations were
#: read at their pass line's leverage (:func:`_standardized`) the tails were heavier than
#: Gaussian (kurtosis 3.3) and these were 0-1 % and 5-9 %.
ALPHA = 0.001
#: A point is at a target if closer than this fraction of the target's distance to its nearest
#: neighbour target: recorded positions scatter around a target (0.3 mm) by far less than the
#: targets are apart, however unevenly ISO 230-2 spaces them.
TARGET_TOL_FRAC = 0.25
#: Largest share of a run's tested points that may be flagged (at least 2, the two passes of one
#: target); beyond it the run's passes disagree systematically, not at isolated readings.
MAX_RUN_SHARE = 0.1
#: Points a run keeps whatever is flagged: its set-up line (2) and a shape over ISO 230-2's
#: minimum of five targets; a run that would keep fewer keeps its flagged points.
MIN_POINTS_LEFT = 5
#: Independent deviations a run needs for a scale of its own to shrink toward (fewer: its group's).
MIN_OWN_POINTS = 5
#: A run's own scale replaces its group's when larger by this many sampling sds of the MAD.
NOISIER_RUN_SDS = 3.0
#: Relative sampling sd of the MAD scale of n normal values, times sqrt(n) (asymptotic
#: efficiency 37 %: sqrt(1 / 0.37 / 2) = 1.17, Rousseeuw & Croux 1993).
MAD_REL_SD = 1.17
#: Rows beyond this |z| are left out of their pass's line (Gaussian rows: 0.3 % of them).
FIT_CUT_Z = 3.0
#: Significance of a group's noise changing along the travel (:func:`_profile`).
PROFILE_ALPHA = 0.001
#: Largest change of a group's noise scale along the travel that the profile follows, either way.
MAX_PROFILE = 4.0
#: Share of a run's second differences (:func:`isolated_readings`) that count as independent:
#: neighbouring ones of white noise correlate by -2/3 and those two apart by 1/6 (equal spacing),
#: so a mean of their squares has 1 + 2 (4/9 + 1/36) = 1.94 times the variance of independent ones.
SECOND_DIFF_INDEPENDENT = 1.0 / 1.94
#: Relative difference of two |z| that are one statistic to rounding (an end row and its neighbour).
TIE_RTOL = 1e-9
#: Refits of the pass lines after the median start.
LINE_ITERATIONS = 2
#: Order of the repeatability's pseudo-residuals (divided differences of DIFF_ORDER + 1
#: neighbouring readings of a pass): what differs between passes smoothly along them (a thermal
#: change while the run warms, times the component's shape) leaks in through its DIFF_ORDER-th
#: derivative. Order 2 let a 3 °C warm-up of every run raise a vertical component's estimate
#: from 0.40 to 0.74 um (17 targets); order 3 to 0.61, for ~20 % fewer degrees of freedom.
DIFF_ORDER = 3
#: Variance of the difference of two values rounded to a step q is q^2 / 6 (each q^2 / 12).
ROUNDING_VAR_DIVISOR = 6.0
#: ... and of one rounded value about the unrounded, q^2 / 12 (uniform over one step).
ROUNDING_VAR_READING = 12.0
#: Normal consistency constant of the median absolute deviation (1 / Phi^-1(3/4)).
MAD_TO_SD = 1.482602218505602


@dataclass(frozen=True)
class OutlierScreen:
    """Result of :func:`screen_outliers` for n rows.

    flagged : (n,) bool, isolated reading errors.
    deviation_um : (n,) the point less the other passes' median at its target and its pass's
        line, um (nan where not tested).
    z : (n,) deviation / the run's scale (nan where not tested).
    threshold_z : float, the bound |z| must exceed.
    n_tested : int, points tested (at targets that two or more passes visit).
    n_runs_tested : int.
    not_isolated_runs : (k,) int run codes with more than :data:`MAX_RUN_SHARE` of their tested
        points above the bound (none of them flagged).
    """

    flagged: np.ndarray
    deviation_um: np.ndarray
    z: np.ndarray
    threshold_z: float
    n_tested: int
    n_runs_tested: int
    not_isolated_runs: np.ndarray


def _group_median(key: np.ndarray, values: np.ndarray, n_groups: int) -> np.ndarray:
    """(n_groups,) median of ``values`` per integer ``key`` in [0, n_groups) (nan if empty)."""
    order = np.lexsort((values, key))
    k, v = key[order], values[order]
    cnt = np.bincount(k, minlength=n_groups)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    out = np.full(n_groups, np.nan)
    has = cnt > 0
    lo = start[has] + (cnt[has] - 1) // 2
    hi = start[has] + cnt[has] // 2
    out[has] = 0.5 * (v[lo] + v[hi])
    return out


def _pass_line(pass_id: np.ndarray, s: np.ndarray, d: np.ndarray, w: np.ndarray,
               n_pass: int) -> tuple[np.ndarray, np.ndarray]:
    """``(line, h)`` (n,): each row's pass least-squares line in s of ``d`` over the rows with
    weight w (0/1), and its leverage there, 1 / m + (s - mean s)^2 / Sxx over the pass's m rows
    in the fit (0 in a pass with none): a row in the fit deviates from its line by sigma^2 (1 - h),
    one left out by sigma^2 (1 + h) (the line's error at it adds)."""
    sw = np.bincount(pass_id, w, n_pass)
    ok = sw > 0
    sw1 = np.where(ok, sw, 1.0)
    sm = np.bincount(pass_id, w * s, n_pass) / sw1
    dm = np.bincount(pass_id, w * d, n_pass) / sw1
    sc = s - sm[pass_id]
    sss = np.bincount(pass_id, w * sc * sc, n_pass)
    sloped = sss > 1e-12 * np.maximum(sw, 1.0)
    slope = np.divide(np.bincount(pass_id, w * sc * (d - dm[pass_id]), n_pass), sss,
                      out=np.zeros(n_pass), where=sloped)
    h = np.where(ok, 1.0 / sw1, 0.0)[pass_id] + np.divide(sc * sc, sss[pass_id], out=np.zeros(sc.size),
                                                           where=sloped[pass_id])
    return dm[pass_id] + slope[pass_id] * sc, h


def screen_outliers(run: np.ndarray, s_mm: np.ndarray, y_um: np.ndarray, forward: np.ndarray,
                    group: np.ndarray | None = None, alpha: float = ALPHA) -> OutlierScreen:
    """Flag isolated reading errors (module docstring).

    Parameters
    ----------
    run : (n,) int
        Run code of each row (any integers).
    s_mm : (n,) float
        Position along the run's path, mm (the moving axis' coordinate, or the distance along a
        diagonal).
    y_um : (n,) float
        Measured error, um.
    forward : (n,) bool
        ``travel == 'forward'``.
    group : (n,) int, optional
        Instrument group of each row's run (e.g. straightness optics vs diagonal laser), whose
        runs share a pooled noise scale; default one group.
    alpha : float
        Family-wise false-flag rate.

    Rows must be in time order within each run (rows of different runs may interleave).
    """
    run = np.asarray(run)
    s = np.asarray(s_mm, dtype=float)
    y = np.asarray(y_um, dtype=float)
    fw = np.asarray(forward, dtype=bool)
    n = y.size
    nan = np.full(n, np.nan)
    empty = OutlierScreen(np.zeros(n, dtype=bool), nan, nan.copy(), float("inf"), 0, 0, np.zeros(0, dtype=np.int64))
    if n == 0:
        return empty
    grp = np.zeros(n, dtype=np.int64) if group is None else np.unique(np.asarray(group), return_inverse=True)[1]
    tg = _passes_and_targets(run, s, fw)
    run_codes, rid, R, pass_id, n_pass, target, n_target, tested = (
        tg.run_codes, tg.rid, tg.R, tg.pass_id, tg.n_pass, tg.target, tg.n_target, tg.tested)
    if not tested.any():
        return empty

    # 3. deviation from the other passes' median at the target, less the pass's line; then again
    # with each target's worst flagged reading out of the others' median (with three passes a
    # wrong reading pulls the other two's medians by half its size)
    step_q = rounding_step(y)
    t_z = float(norm.isf(alpha / (2.0 * tested.sum())))
    tgt = np.where(tested, target, -1)
    d0 = y - _others_median(tgt, y, tested, n_target)
    dev, z = _standardized(d0, tested, pass_id, s, rid, grp, R, n_pass, step_q)
    over = tested & (np.abs(np.nan_to_num(z)) > t_z)
    if over.any():
        cand = np.flatnonzero(over)
        cand = cand[np.argsort(-np.abs(z[cand]), kind="stable")]
        worst = cand[np.unique(tgt[cand], return_index=True)[1]]
        member = tested.copy()
        member[worst] = False
        d1 = y - _others_median(tgt, y, member, n_target)
        d0 = np.where(np.isfinite(d1), d1, d0)  # a target with no other reading keeps its first
        dev, z = _standardized(d0, tested, pass_id, s, rid, grp, R, n_pass, step_q)
    over = tested & (np.abs(z) > t_z)
    n_over = np.bincount(rid[over], minlength=R)
    n_test = np.bincount(rid[tested], minlength=R)
    crowded = n_over > np.maximum(2, MAX_RUN_SHARE * n_test)
    flagged = over & ~crowded[rid]
    # a run keeps what a fit needs of it, whatever is flagged
    left = np.bincount(rid, minlength=R) - np.bincount(rid[flagged], minlength=R)
    flagged &= (left >= MIN_POINTS_LEFT)[rid]
    return OutlierScreen(flagged, dev, z, t_z, int(tested.sum()), int(np.count_nonzero(n_test)),
                         run_codes[np.flatnonzero(crowded)])


def isolated_readings(run: np.ndarray, s_mm: np.ndarray, r_um: np.ndarray, forward: np.ndarray, kind: np.ndarray,
                      step_um: float = 0.0, alpha: float = ALPHA,
                      feature: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Reading errors of runs measured once at their targets (one pass), from a model's residual.

    :func:`screen_outliers` needs a run's other passes; a run measured forward only has none. A
    model fitted to every run of the component (its straightness shape) leaves a residual that
    holds the noise, the effects the model lacks and, at a wrong reading, the reading error less
    the share the shape took of it. An effect is smooth along the run (an Abbe or thermal shape
    times its offset or temperature) or shared by the runs of its kind (a load's support point
    in every cutting run); a reading error is neither. So each residual is taken less the line
    through its two neighbours along the pass (the two beyond it at an end), scaled by that
    difference's sd for white noise, sqrt(1 + a^2 + b^2) with a, b the line's weights, and over
    the scale :func:`screen_outliers` uses, over the rows of the row's kind (its MAD, where
    larger its profile along the travel or its run's own shrunk toward it). A row is flagged
    where that exceeds the two-sided Bonferroni bound over the rows tested at ``alpha``, is the
    largest within two rows along the pass (a wrong reading also moves the differences that use
    it), and no other run of its ``feature`` (default: its kind) is beyond half the bound with
    the same sign within :data:`TARGET_TOL_FRAC` of a target spacing of it (a feature the runs
    share; the share of a wrong reading that the shape takes leaves the other runs the opposite
    sign). A run with more than :data:`MAX_RUN_SHARE` of its rows (and over 2) beyond the bound
    has none flagged (its residual is structure, not isolated readings); a run keeps at least
    :data:`MIN_POINTS_LEFT` points.

    Parameters
    ----------
    run : (n,) int, run code of each row.
    s_mm : (n,) float, position along the run's path, mm.
    r_um : (n,) float, the model's residual, um (a run's nuisance line removed or not: the
        differences cancel any line).
    forward : (n,) bool.
    kind : (n,) each row's run kind (e.g. component and condition).
    step_um : float, the readings' rounding step (:func:`rounding_step`), 0 for unrounded.
    alpha : float, family-wise false-flag rate.
    feature : (n,) optional: rows whose runs can share a feature at one position ``s_mm`` have
        one label (default ``kind``). Body diagonals of one kind run along different paths: what
        one of them shows at a distance along its path is no feature of another's.

    Returns ``(flagged (n,) bool, deviation_um (n,), z (n,), threshold_z)``: deviation = the
    residual less its neighbours' line (nan where not tested).
    """
    run = np.asarray(run)
    s = np.asarray(s_mm, dtype=float)
    r = np.asarray(r_um, dtype=float)
    n = r.size
    nan = np.full(n, np.nan)
    if n < 3:
        return np.zeros(n, dtype=bool), nan, nan.copy(), float("inf")
    rid = np.unique(run, return_inverse=True)[1]
    key = rid * 2 + np.asarray(forward, dtype=bool)
    order = np.lexsort((s, key))
    ko, so, ro = key[order], s[order], r[order]
    first = np.r_[True, ko[1:] != ko[:-1]]
    last = np.r_[ko[1:] != ko[:-1], True]
    size = np.bincount(ko)[ko]
    i = np.arange(n)
    # neighbours: the two either side inside, the next two at an end (passes of 3 points or more)
    lo = np.where(first, i + 1, np.where(last, i - 2, i - 1))
    hi = np.where(first, i + 2, np.where(last, i - 1, i + 1))
    ok = size >= 3
    lo, hi = np.clip(lo, 0, n - 1), np.clip(hi, 0, n - 1)
    span = so[hi] - so[lo]
    ok &= span > 0
    b = np.divide(so - so[lo], span, out=np.zeros(n), where=ok)  # line through lo, hi: (1 - b) r_lo + b r_hi
    dev_o = ro - ((1.0 - b) * ro[lo] + b * ro[hi])
    sd_o = np.sqrt(1.0 + (1.0 - b) ** 2 + b**2)
    dev, sd = nan.copy(), np.ones(n)
    dev[order], sd[order] = np.where(ok, dev_o, np.nan), sd_o
    tested = np.isfinite(dev)
    if not tested.any():
        return np.zeros(n, dtype=bool), dev, nan.copy(), float("inf")
    scaled = dev / sd
    # the scale of the passes' screen over the rows of a kind (:func:`_scale`: its MAD, its
    # profile along the travel, each run's own shrunk toward it); the rounding of one reading
    # (step^2 / 12) is that of the scaled difference
    k_id = np.unique(np.asarray(kind), return_inverse=True)[1]
    R = int(rid.max()) + 1
    t_z = float(norm.isf(alpha / (2.0 * tested.sum())))
    u = _place_in_run(rid, s, R)
    unit = _scale(rid, k_id, scaled, tested, R, step_um / np.sqrt(2.0), u, key, SECOND_DIFF_INDEPENDENT)
    # once more without the rows near one beyond the bound: a wrong reading raises the
    # differences of the two either side too, and at a pass's end the profile along the travel
    # would follow them (a reading 9 um off at a run's end came out 4.3 sd, its own scale doubled)
    oo = (np.abs(np.nan_to_num(scaled / unit)) > t_z)[order]
    near_o = oo.copy()
    for k in (-2, -1, 1, 2):
        j, same = _along_pass(ko, k)
        near_o |= same & oo[j]
    near = np.zeros(n, dtype=bool)
    near[order] = near_o
    if near.any():
        unit = _scale(rid, k_id, scaled, tested & ~near, R, step_um / np.sqrt(2.0), u, key, SECOND_DIFF_INDEPENDENT)
    z = scaled / unit
    za = np.abs(np.nan_to_num(z))
    # a peak: at least the |difference| / sd of the rows within two along the pass (the rows whose
    # differences hold this reading, an end's included), before the scale (which the profile
    # along the travel makes differ a little from row to row)
    sa = np.abs(np.nan_to_num(scaled))
    zo = sa[order]
    zt = zo * (1.0 + TIE_RTOL)  # an end row and its neighbour tie, to rounding (:func:`_end_tie`)
    top = np.ones(n, dtype=bool)
    for k in (-2, -1, 1, 2):
        j, same = _along_pass(ko, k)
        top &= ~same | (zt >= zo[j])
    peak = np.zeros(n, dtype=bool)
    peak[order] = top
    peak = _end_tie(peak, order, first, last, ko, so, ro, sa, za, unit, t_z)
    cand = np.flatnonzero(tested & (za > t_z) & peak)
    flagged = np.zeros(n, dtype=bool)
    shares = np.asarray(kind if feature is None else feature)
    for c in cand:  # few: the rows beyond a Bonferroni bound
        same = (shares == shares[c]) & (rid != rid[c]) & (np.nan_to_num(z) * np.sign(z[c]) > 0.5 * t_z)
        gap = np.min(np.abs(np.diff(np.unique(s[rid == rid[c]])))) if np.sum(rid == rid[c]) > 1 else 0.0
        if not np.any(same & (np.abs(s - s[c]) <= TARGET_TOL_FRAC * max(gap, 0.0) + 1e-9)):
            flagged[c] = True
    n_tested = np.bincount(rid[tested], minlength=R)
    crowded = np.bincount(rid[flagged], minlength=R) > np.maximum(2, MAX_RUN_SHARE * n_tested)
    left = np.bincount(rid, minlength=R) - np.bincount(rid[flagged], minlength=R)
    flagged &= ~crowded[rid] & (left >= MIN_POINTS_LEFT)[rid]
    return flagged, dev, z, t_z


def _along_pass(ko: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(j, same)`` (n,) for rows in pass order (``ko`` each row's pass, contiguous): the index
    of the row k places on (clipped to the rows), and whether it is in the same pass."""
    i = np.arange(ko.size)
    j = np.clip(i + k, 0, ko.size - 1)
    return j, (i + k == j) & (ko[j] == ko)


def _end_tie(peak, order, first, last, ko, so, ro, sa, za, unit, t_z):
    """(n,) ``peak`` with each tie at a pass's end resolved (arrays ``first, last, ko, so, ro``
    in pass order; ``peak``, ``sa`` (|difference| / its sd), ``za`` (|z|) and ``unit`` (each
    row's noise scale, um) in row order). A pass's end row and its neighbour are tested by the
    same three readings (their differences are one second divided difference, scaled alike), so
    a wrong reading at either gives both one |z|.
    The neighbour is tested again against the line through the two readings beyond it, away
    from the end: it stays the peak if that is beyond half the tie's |z| (it is the wrong one:
    it is as far off that line), else the end row does (the neighbour is off by no more than the
    shape's ringing from the end's wrong reading)."""
    n = ko.size
    zo, so_, uo = za[order], sa[order], unit[order]
    pk = peak[order].copy()
    i = np.arange(n)
    for is_end, step in ((last, -1), (first, 1)):
        e = i[is_end & pk & (zo > t_z)]
        m, a, b = e + step, e + 2 * step, e + 3 * step
        ok = (b >= 0) & (b < n)
        e, m, a, b = e[ok], m[ok], a[ok], b[ok]
        ok = (ko[b] == ko[e]) & pk[m] & np.isclose(so_[m], so_[e], rtol=TIE_RTOL, atol=0.0)
        e, m, a, b = e[ok], m[ok], a[ok], b[ok]
        if e.size == 0:
            continue
        w = (so[m] - so[a]) / (so[b] - so[a])  # the line through a, b at m: (1 - w) r_a + w r_b
        alt = np.abs(ro[m] - ((1.0 - w) * ro[a] + w * ro[b])) / np.sqrt(1.0 + (1.0 - w) ** 2 + w**2) / uo[m]
        bad_m = alt > 0.5 * zo[e]
        pk[m], pk[e] = bad_m, ~bad_m
    out = np.zeros(n, dtype=bool)
    out[order] = pk
    return out


@dataclass(frozen=True)
class Repeatability:
    """Result of :func:`repeatability` for G groups.

    sigma_um : (G,) sd of one reading about its run's other passes at the same target, um (nan
        where the group has no target visited twice).
    dof : (G,) degrees of freedom of ``sigma_um`` (0 where nan): its relative sampling sd is
        ~ 1 / sqrt(2 dof) for Gaussian noise.
    n_points : (G,) readings that enter it.
    n_runs : (G,) runs that enter it.
    """

    sigma_um: np.ndarray
    dof: np.ndarray
    n_points: np.ndarray
    n_runs: np.ndarray


def repeatability(run: np.ndarray, s_mm: np.ndarray, y_um: np.ndarray, forward: np.ndarray,
                  group: np.ndarray, n_groups: int, skip_runs: np.ndarray | None = None) -> Repeatability:
    """Noise of one reading per instrument group, from the runs' own repeated passes, with no model.

    Every machine error is the same at a target in every pass of a run but for what changes with
    the direction of motion or in time while the run is measured: a reversal (a constant per
    pass), a drift (a line), and a thermal change while the run warms (the temperature's change
    times the component's shape, smooth along the pass). A reading less its target's mean over
    the run's passes holds the noise and those; a divided difference of :data:`DIFF_ORDER` + 1
    neighbouring such values of one pass, scaled to unit variance (a pseudo-residual: Gasser,
    Sroka & Jennen-Steinmetz 1986 for order 2, on uneven spacing), holds the noise alone, up to
    the DIFF_ORDER-th derivative of the passes' smooth differences. With ``e = A K y`` (A the
    differences' weights, K the removal of the target means) the pseudo-residuals' covariance is
    ``sigma^2 S``, ``S = A K A'``: ``sigma^2 = sum e^2 / tr S`` pooled over a group's runs, and
    ``dof = tr(S)^2 / ||S||_F^2`` (Satterthwaite: exact variance of the estimate for Gaussian
    noise). Never below the rounding's variance of one reading (step^2 / 12: a file rounded
    coarser than the noise repeats its values exactly). Squared pseudo-residuals, not a MAD: a
    least-squares weight needs the variance, tails included. Only targets that every pass of the
    run visits enter (with one missing, the target's mean would lack that pass's constant and
    line, a step along the others). Isolated reading errors are to be left out before
    (:func:`screen_outliers`), and runs whose passes differ in a way no smooth function does
    (``not_isolated_runs``) passed as ``skip_runs``.

    Parameters
    ----------
    run, s_mm, y_um, forward : (n,) as for :func:`screen_outliers` (rows in time order per run).
    group : (n,) int in [0, n_groups), the instrument group of each row's run.
    n_groups : int
    skip_runs : (k,) run codes (values of ``run``) that do not enter, optional.
    """
    run = np.asarray(run)
    s = np.asarray(s_mm, dtype=float)
    y = np.asarray(y_um, dtype=float)
    grp = np.asarray(group, dtype=np.int64)
    zeros = np.zeros(n_groups)
    none = Repeatability(np.full(n_groups, np.nan), zeros, zeros.astype(np.int64), zeros.astype(np.int64))
    if y.size == 0:
        return none
    tg = _passes_and_targets(run, s, np.asarray(forward, dtype=bool))
    use = tg.tested.copy()
    if skip_runs is not None and len(skip_runs):
        use &= ~np.isin(tg.run_codes, np.asarray(skip_runs))[tg.rid]
    idx = np.flatnonzero(use)
    if idx.size == 0:
        return none
    # targets that every pass of the run visits once: at one that a pass misses, the target mean
    # would lack that pass's constant, line and thermal change, a step along the others' passes
    t, pid, rid = tg.target[idx], tg.pass_id[idx], tg.rid[idx]
    p_run = np.zeros(tg.R, dtype=np.int64)
    np.add.at(p_run, rid[np.unique(pid, return_index=True)[1]], 1)
    reads = np.bincount(t, minlength=tg.n_target)
    visits = np.bincount(np.unique(t * tg.n_pass + pid) // tg.n_pass, minlength=tg.n_target)
    idx = idx[(reads[t] == p_run[rid]) & (visits[t] == p_run[rid]) & (p_run[rid] >= 2)]
    if idx.size == 0:
        return none
    # each pass in order along s; a reading less its target's mean over the run's passes
    idx = idx[np.lexsort((s[idx], tg.pass_id[idx]))]
    t, pid, rid, st, yt = tg.target[idx], tg.pass_id[idx], tg.rid[idx], s[idx], y[idx]
    cnt_t = np.maximum(np.bincount(t, minlength=tg.n_target), 1)
    r = yt - (np.bincount(t, yt, tg.n_target) / cnt_t)[t]
    # pseudo-residuals of DIFF_ORDER + 1 neighbours of one pass (docstring)
    m = DIFF_ORDER
    i = np.arange(max(idx.size - m, 0))
    same = np.ones(i.size, dtype=bool)
    for k in range(1, m + 1):
        same &= (pid[i + k] == pid[i]) & (st[i + k] > st[i + k - 1])
    i = i[same]
    if i.size == 0:
        return none
    pos = np.stack([st[i + k] for k in range(m + 1)], axis=1)  # (q, m + 1)
    W = np.ones_like(pos)
    for k in range(m + 1):
        for j in range(m + 1):
            if j != k:
                W[:, k] /= pos[:, k] - pos[:, j]
    W /= np.sqrt(np.sum(W * W, axis=1, keepdims=True))
    e = np.sum(W * np.stack([r[i + k] for k in range(m + 1)], axis=1), axis=1)
    # e = A K y, A (q, u) the weights on the used readings and K = I - (target means): its
    # covariance is sigma^2 A K A' =: sigma^2 S, so E[sum e^2] = sigma^2 tr S and, for Gaussian
    # noise, var = 2 sigma^4 ||S||_F^2: Satterthwaite's degrees of freedom tr(S)^2 / ||S||_F^2
    q, u = i.size, idx.size
    A = sparse.csr_matrix((W.ravel(), (np.repeat(np.arange(q), m + 1), (i[:, None] + np.arange(m + 1)).ravel())),
                          shape=(q, u))
    AT = A @ sparse.csr_matrix((np.ones(u), (np.arange(u), t)), shape=(u, tg.n_target))  # (q, targets)
    S = (A @ A.T - AT @ sparse.diags(1.0 / cnt_t) @ AT.T).tocoo()  # A K A', K = I - T D T'
    g_q = grp[idx[i + m // 2]]  # every pseudo-residual lies in one run, so in one group
    diag = S.row == S.col
    vv = np.bincount(g_q[S.row[diag]], S.data[diag], n_groups)  # tr S per group
    ff = np.bincount(g_q[S.row], S.data**2, n_groups)  # ||S||_F^2 per group
    ss = np.bincount(g_q, e * e, n_groups)
    dof = np.divide(vv**2, ff, out=np.zeros(n_groups), where=ff > 0)
    i = i + m // 2  # the pseudo-residual's middle reading, for the runs that enter
    has = vv > 0
    # a file rounded coarser than the noise repeats its values exactly (e ~ 0), but each reading
    # is still off the truth by its rounding: at least step^2 / 12 (uniform error of one step)
    g_idx = grp[idx]
    floor = np.array([rounding_step(yt[g_idx == g]) ** 2 / ROUNDING_VAR_READING for g in range(n_groups)])
    sigma = np.where(has, np.sqrt(np.maximum(ss / np.where(has, vv, 1.0), floor)), np.nan)
    enters = np.zeros(tg.R, dtype=bool)  # runs with a pseudo-residual
    enters[rid[i]] = True
    g_run = np.zeros(tg.R, dtype=np.int64)
    g_run[tg.rid] = grp
    n_pts = np.bincount(g_run, np.where(enters, np.bincount(rid, minlength=tg.R), 0), n_groups).astype(np.int64)
    n_runs = np.bincount(g_run, enters.astype(float), n_groups).astype(np.int64)
    return Repeatability(sigma, np.where(has, dof, 0.0), n_pts, n_runs)


@dataclass(frozen=True)
class _Targets:
    """Passes and targets of the rows of :func:`screen_outliers` (its steps 1 and 2).

    run_codes (R,), rid (n,) run index; pass_id (n,) in [0, n_pass); target (n,) in
    [0, n_target) or -1 (a point at no target of its run's fullest pass); tested (n,) bool: at a
    target two or more passes visit.
    """

    run_codes: np.ndarray
    rid: np.ndarray
    R: int
    pass_id: np.ndarray
    n_pass: int
    target: np.ndarray
    n_target: int
    tested: np.ndarray


def _passes_and_targets(run: np.ndarray, s: np.ndarray, fw: np.ndarray) -> _Targets:
    """Steps 1 and 2 of the module docstring: each row's pass and target (:class:`_Targets`)."""
    run_codes, rid = np.unique(run, return_inverse=True)
    R = run_codes.size

    # 1. passes: (run, travel) in time order, split at a step back of more than half the span
    pass_id = pass_index(rid, s, fw)
    n_pass = int(pass_id.max()) + 1
    pass_run = np.zeros(n_pass, dtype=np.int64)
    pass_run[pass_id] = rid

    # 2. targets: the points of the run's fullest pass; another pass's point belongs to the
    # nearest of them if within TARGET_TOL_FRAC of that target's gap to its neighbours
    per_pass = np.bincount(pass_id, minlength=n_pass)
    best = np.full(R, -1, dtype=np.int64)
    most = np.zeros(R, dtype=np.int64)
    np.maximum.at(most, pass_run, per_pass)
    full = np.flatnonzero(per_pass == most[pass_run])
    best[pass_run[full[::-1]]] = full[::-1]  # the first fullest pass of each run
    is_ref = pass_id == best[rid]
    lift = (np.nanmax(s) - np.nanmin(s) + 1.0) * rid  # runs apart on one line: s + lift
    sg = s - np.nanmin(s) + lift
    ref = np.flatnonzero(is_ref)
    ref = ref[np.argsort(sg[ref], kind="stable")]
    rs, rr = sg[ref], rid[ref]
    same_l = np.r_[False, rr[1:] == rr[:-1]]
    same_r = np.r_[rr[1:] == rr[:-1], False]
    gl = np.where(same_l, np.r_[np.inf, np.diff(rs)], np.inf)
    gr = np.where(same_r, np.r_[np.diff(rs), np.inf], np.inf)
    gap = np.minimum(gl, gr)
    j = np.clip(np.searchsorted(rs, sg), 1, max(rs.size - 1, 1))
    left = np.clip(j - 1, 0, rs.size - 1)
    right = np.clip(j, 0, rs.size - 1)
    near = np.where(np.abs(sg - rs[left]) <= np.abs(rs[right] - sg), left, right)
    ok = (rr[near] == rid) & (np.abs(sg - rs[near]) <= TARGET_TOL_FRAC * gap[near])
    ok |= is_ref
    near[is_ref] = np.searchsorted(rs, sg[is_ref])  # a reference point is its own target
    target = np.where(ok, near, -1)
    n_target = rs.size
    # a target is tested if two or more passes visit it
    has = target >= 0
    tp = np.unique(target[has] * n_pass + pass_id[has])
    passes_at = np.bincount(tp // n_pass, minlength=n_target)
    tested = has & (passes_at[np.maximum(target, 0)] >= 2)
    return _Targets(run_codes, rid, R, pass_id, n_pass, target, n_target, tested)


def pass_index(rid: np.ndarray, s_mm: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """(n,) int pass of every row, numbered in order of (run, travel, time): a run's rows one way
    (``forward`` (n,) bool) in time order, split where the position ``s_mm`` steps back against
    their net direction by over half their span (:func:`split_passes`: ISO 230-2's repeated
    cycles in one set-up). ``rid`` (n,) dense run index; rows in time order within a run."""
    n = s_mm.size
    fw = np.asarray(forward, dtype=bool)
    order = np.lexsort((np.arange(n), fw, rid))  # stable: time order kept within (run, travel)
    key = rid[order] * 2 + fw[order]
    so = np.asarray(s_mm, dtype=float)[order]
    kstart = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    sign = np.sign(so[np.r_[kstart[1:], so.size] - 1] - so[kstart])  # each key's net direction
    sgn = np.repeat(np.where(sign == 0, 1.0, sign), np.diff(np.r_[kstart, so.size]))
    out = np.empty(n, dtype=np.int64)
    out[order] = split_passes(key, so, sgn)
    return out


def split_passes(key: np.ndarray, s_mm: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """(n,) int pass index (0, 1, ... in row order) of rows grouped by ``key`` (each key's rows
    contiguous, in time order). A key's rows start a new pass where the position ``s_mm`` steps
    back against ``sign`` (each row's direction of motion, +1 / -1; 0 never restarts) by more
    than half the key's span: ISO 230-2's repeated cycles in one set-up start again at the first
    target. The key's span is taken over its own rows (max and min from +-inf, so that negative
    coordinates count)."""
    key = np.asarray(key, dtype=np.int64)
    s_mm = np.asarray(s_mm, dtype=float)
    n_key = int(key.max()) + 1
    hi, lo = np.full(n_key, -np.inf), np.full(n_key, np.inf)
    np.maximum.at(hi, key, s_mm)
    np.minimum.at(lo, key, s_mm)
    span = np.where(np.isfinite(hi), hi - lo, 0.0)
    first = np.r_[True, key[1:] != key[:-1]]
    step = np.r_[0.0, np.diff(s_mm)]
    restart = ~first & (step * sign < -0.5 * span[key])
    return np.cumsum(first | restart) - 1


def _others_median(key: np.ndarray, v: np.ndarray, member: np.ndarray, n_groups: int) -> np.ndarray:
    """(n,) per row, the median of ``v`` over the *other* member rows of its group ``key`` (rows
    with key < 0: nan; a group with no other member: nan). Member rows leave themselves out;
    non-member rows get the median of all members."""
    n = v.size
    out = np.full(n, np.nan)
    idx = np.flatnonzero(member & (key >= 0))
    if idx.size == 0:
        return out
    order = idx[np.lexsort((v[idx], key[idx]))]
    k, vals = key[order], v[order]
    cnt = np.bincount(k, minlength=n_groups)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    rank = np.arange(order.size) - start[k]
    m = cnt[k]
    ok = m >= 2
    lo, hi = (m - 2) // 2, (m - 1) // 2  # the middle of the m - 1 others, by their own rank
    olo, ohi = lo + (lo >= rank), hi + (hi >= rank)  # the same rows by rank among all m
    out[order[ok]] = 0.5 * (vals[(start[k] + olo)[ok]] + vals[(start[k] + ohi)[ok]])
    rest = np.flatnonzero(~member & (key >= 0))
    if rest.size:
        out[rest] = _group_median(k, vals, n_groups)[key[rest]]
    return out


def _standardized(d0, tested, pass_id, s, rid, grp, R, n_pass, step_q):
    """``(dev, z)`` (n,): ``d0`` less its pass's line (started at the pass's median, then least
    squares over the rows within :data:`FIT_CUT_Z`), and that over its scale (:func:`_scale`),
    each row's at its leverage (:func:`_pass_line`): ``z = dev / sqrt(1 -+ h) / scale`` of those
    ratios. A row left out of its line deviates by more than the rows that drew it: read at one
    scale, a Gaussian row 3.5 sd off at a pass end (h ~ 0.24 of 15 rows) came out at z 4.6, and
    |z| of clean five-cycle runs had a kurtosis of 3.3 (3.0 at its leverage); under noise
    correlated in time (lag-1 0.7) 5 false reading errors in 8 campaigns at z 5.4-6.2."""
    d0 = np.where(tested, d0, 0.0)
    line = np.nan_to_num(_group_median(pass_id[tested], d0[tested], n_pass))[pass_id]
    spread = np.ones(d0.size)  # the line's leverage factor sqrt(1 -+ h), 1 about the median start
    u = _place_in_run(rid, s, R)
    for it in range(LINE_ITERATIONS + 1):
        dev = np.where(tested, d0 - line, np.nan)
        ratio = dev / spread
        z = ratio / _scale(rid, grp, ratio, tested, R, step_q, u, pass_id)
        if it < LINE_ITERATIONS:
            w = (tested & (np.abs(np.nan_to_num(z)) <= FIT_CUT_Z)).astype(float)
            line, h = _pass_line(pass_id, s, d0, w, n_pass)
            inside = np.where(w > 0, 1.0 - h, 1.0 + h)
            spread = np.where(inside > 0.0, np.sqrt(np.abs(inside)), 1.0)
    return dev, z


def _scale(rid: np.ndarray, grp: np.ndarray, dev: np.ndarray, tested: np.ndarray, R: int, step_q: float,
           u: np.ndarray, pass_id: np.ndarray, independent: float = 1.0) -> np.ndarray:
    """(n,) each row's noise scale of ``dev``: its group's MAD scale, or where larger its group's
    along the travel (:func:`_profile`: noise that grows along the beam) or its run's own shrunk
    toward the group's (:func:`_shrunk`: runs of unlike noise), or its run's own where that is
    larger by more than :data:`NOISIER_RUN_SDS` of its sampling sd (a noisier run, not one whose
    few points scatter a little more by chance); with the rounding step's variance of a
    difference (step^2 / 6) added. ``u`` (n,): each row's place in its run's span
    (:func:`_place_in_run`); ``independent``: the share of a run's deviations that count as
    independent in the sampling sd of its scale (1: every one)."""
    a = np.abs(np.where(tested, dev, 0.0))
    n_grp = int(grp.max()) + 1
    own = MAD_TO_SD * _group_median(rid[tested], a[tested], R)
    n_own = np.bincount(rid[tested], minlength=R)
    pooled = MAD_TO_SD * _group_median(grp[tested], a[tested], n_grp)
    base = np.nan_to_num(pooled[grp])
    o = np.nan_to_num(own[rid])
    noisier = o > base * (1.0 + NOISIER_RUN_SDS * MAD_REL_SD / np.sqrt(np.maximum(independent * n_own[rid], 1)))
    # the profile's level is the MAD of the rows it makes alike (a MAD of rows of unlike noise is
    # their median's); never below the group's: a stretch where a quieter noise is fitted keeps
    # the group's scale (its pass lines' error, dominated by the noisy stretch, is in its rows)
    prof = _profile(a, u, grp, tested, base, n_grp)
    level = np.nan_to_num((MAD_TO_SD * _group_median(grp[tested], (a / prof)[tested], n_grp))[grp])
    local = np.maximum(level * prof, base)
    # a deviation is a difference of rounded values: their rounding adds q^2 / 6 to its variance,
    # which a MAD of mostly equal values (0 when most passes agree to the digit) does not see
    # deviations from the other passes at a target hold its passes - 1 independent values
    run_of_pass = np.zeros(int(pass_id.max()) + 1, dtype=np.int64)
    run_of_pass[pass_id] = rid
    passes = np.bincount(run_of_pass[np.unique(pass_id[tested])], minlength=R)
    n_ind = independent * n_own * np.maximum(passes - 1, 1) / np.maximum(passes, 1)
    sc = np.where(noisier, np.maximum(o, local), np.maximum(local, _shrunk(own, n_ind, pooled, rid, grp, R, n_grp)))
    return np.maximum(np.sqrt(sc**2 + step_q**2 / ROUNDING_VAR_DIVISOR), 1e-12)


def _place_in_run(rid: np.ndarray, s: np.ndarray, R: int) -> np.ndarray:
    """(n,) each row's place in its run's span of ``s``, in [0, 1] (0 where the run does not move)."""
    lo, hi = np.full(R, np.inf), np.full(R, -np.inf)
    np.minimum.at(lo, rid, s)
    np.maximum.at(hi, rid, s)
    return np.clip((s - lo[rid]) / np.where(hi > lo, hi - lo, 1.0)[rid], 0.0, 1.0)


def _shrunk(own: np.ndarray, n_ind: np.ndarray, pooled: np.ndarray, rid: np.ndarray, grp: np.ndarray, R: int,
            n_grp: int) -> np.ndarray:
    """(n,) each row's run scale shrunk toward its group's (empirical Bayes on the log scale,
    James-Stein): log pooled + k (log own - log pooled), k = tau^2 / (tau^2 + v), with v =
    MAD_REL_SD^2 / n the run's sampling variance (n its independent deviations) and tau^2 the
    spread of the group's runs' true log scales, mean((log own - log pooled)^2 - v) over its
    runs, at least 0. Runs of one instrument alike (tau^2 ~ 0) keep the group's scale,
    whatever one of them scatters by chance; runs that differ in earnest (each set-up its own
    air and alignment: 0.2-0.8 um) keep most of their own. Held to the group's scale, such a
    run's chance tails were flagged on 58 of 200 clean machines with two passes; 18 with this
    (tests/test_outliers.py)."""
    g_run = np.zeros(R, dtype=np.int64)
    g_run[rid] = grp
    ok = (own > 0) & (n_ind >= MIN_OWN_POINTS) & (pooled[g_run] > 0)
    d = np.where(ok, np.log(np.where(ok, own, 1.0)) - np.log(np.where(pooled[g_run] > 0, pooled[g_run], 1.0)), 0.0)
    v = MAD_REL_SD**2 / np.maximum(n_ind, 1)
    m = np.bincount(g_run, ok, n_grp)
    tau2 = np.maximum(np.divide(np.bincount(g_run, np.where(ok, d * d - v, 0.0), n_grp), m, out=np.zeros(n_grp),
                                where=m > 0), 0.0)
    k = tau2[g_run] / (tau2[g_run] + v)
    return np.nan_to_num(pooled[g_run] * np.exp(k * d))[rid]


def _profile(a: np.ndarray, u: np.ndarray, grp: np.ndarray, tested: np.ndarray, base: np.ndarray,
             n_grp: int) -> np.ndarray:
    """(n,) the factor by which a group's noise scale changes along its runs' travel, 1 where it
    does not significantly. A laser's noise grows with the length of air the beam crosses
    (turbulence; a maker's straightness accuracy is +-(0.5 + 0.15 M^2) um over M metres for
    short-range optics): variance c0 + c2 L^2 with L from the laser's end, at either end of the
    run, i.e. a quadratic in u (the row's place in its run's span, [0, 1]). So the squared
    deviation ``a^2`` is regressed on (1, u, u^2) per group over the rows within
    :data:`FIT_CUT_Z` of the current scale, twice; the profile is kept where the F test of the
    two slopes against a constant has p < :data:`PROFILE_ALPHA`, as sqrt(fit / the group's
    mean), within [1 / MAX_PROFILE, MAX_PROFILE]."""
    f = np.ones(a.size)
    X = np.stack([np.ones_like(u), u, u * u], axis=1)  # (n, 3)
    v = a * a
    for _ in range(2):
        w = (tested & (a <= FIT_CUT_Z * base * f)).astype(float)
        G = np.stack([np.stack([np.bincount(grp, w * X[:, i] * X[:, j], n_grp) for j in range(3)], axis=1)
                      for i in range(3)], axis=1)  # (n_grp, 3, 3)
        r = np.stack([np.bincount(grp, w * X[:, i] * v, n_grp) for i in range(3)], axis=1)  # (n_grp, 3)
        nw = G[:, 0, 0]
        ok = nw > 30  # ten points per parameter
        beta = np.zeros((n_grp, 3))
        beta[ok] = (np.linalg.pinv(G[ok]) @ r[ok][:, :, None])[:, :, 0]  # pinv: runs of one target
        fit = np.sum(X * beta[grp], axis=1)
        mean = np.divide(r[:, 0], nw, out=np.zeros(n_grp), where=nw > 0)
        rss1 = np.bincount(grp, w * (v - fit) ** 2, n_grp)
        rss0 = np.bincount(grp, w * (v - mean[grp]) ** 2, n_grp)
        dof = np.maximum(nw - 3.0, 1.0)
        F = np.divide((rss0 - rss1) / 2.0, rss1 / dof, out=np.zeros(n_grp), where=ok & (rss1 > 0))
        use = ok & (fdist.sf(F, 2, dof) < PROFILE_ALPHA) & (mean > 0)
        ratio = np.maximum(fit, 0.0) / np.where(mean > 0, mean, 1.0)[grp]
        f = np.where(use[grp], np.clip(np.sqrt(ratio), 1.0 / MAX_PROFILE, MAX_PROFILE), 1.0)
    return f


def rounding_step(y: np.ndarray) -> float:
    """The data's resolution, um: the smallest positive difference between distinct values (a
    file that writes errors to 0.1 um has steps of 0.1), or 0 for unrounded data."""
    u = np.unique(y)
    if u.size < 2:
        return 0.0
    d = np.diff(u)
    q = float(d.min())
    # unrounded floats have tiny, irregular differences; a rounding step repeats exactly
    return q if q >= 1e-4 and np.mean(np.isclose(d / q, np.round(d / q), atol=1e-6)) > 0.99 else 0.0
