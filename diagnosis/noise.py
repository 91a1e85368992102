"""Noise per instrument, and the row weights of the joint fit.

One campaign often mixes instruments of different noise: straightness optics (a Wollaston
prism, a straightedge and probe: 0.5-1 um over metres) beside a linear interferometer along the
body diagonals (0.1-0.3 um). With every row weighted alike the shapes fit the noisier rows as
closely as the precise ones; the precise diagonals then see the shapes' own estimation error as
structure (the other tool's campaigns, diagonals at 0.1 um beside straightness at 0.8 um:
"diagonal XYZ path" reported as unexplained on 9 of 9 machines), and ``noise_um`` is a blend of
the two. Weighted least squares, each row by 1 / its instrument's variance, is the efficient
fit (Gauss-Markov) and makes one noise the scale of every standardised residual.

Groups: runs of one kind (test, axis, direction: the six straightness components, each
diagonal path, each lateral diagonal), one ``condition`` (a cutting run is read from a machined
surface, not along the laser) and, when the file names one, one ``instrument``. Noise
differs by kind even with one instrument (the air path of a 3 m axis against a 0.8 m one, the
optics turned for a vertical axis); with one noise for all, a component measured 5x noisier
than the rest took its noise for effects (a thermal term of 0.4 um/°C, structure left) and
made ``noise_um`` a blend; two cutting runs 5x noisier inside the X components' groups made
those the reference at a blended 0.7-1.1 um and ``noise_um`` 0.8-0.9 against the laser's 0.3.
Each group's noise is its runs' repeatability
(:func:`fitting.outliers.repeatability`): the scatter of a reading about the same run's other
passes at its target, less what differs between the passes smoothly along them (a reversal, a
drift, a warm-up's thermal change), which no other machine error makes and no model enters. A
residual-based estimate would not do: a squareness the straightness-only model lacks makes the
diagonals' residual large, and weighting them down by it would hide the squareness.

A group is weighted only when its noise differs from the reference group's (the group with the
most readings) by more than :data:`MIN_NOISE_RATIO` and significantly (:data:`ALPHA`); otherwise
its rows keep weight 1. Weights stop at :data:`MAX_NOISE_RATIO` either way. Groups with no
repeated target (one-pass runs) keep weight 1: nothing says their noise differs.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from scipy.stats import f as f_dist

from fitting.outliers import repeatability

from .data import Measurements

__all__ = ["group_key", "instrument_groups", "instrument_labels", "noise_weights", "one_pass_groups", "one_pass_weights",
           "residual_by_run", "MIN_NOISE_RATIO", "MAX_NOISE_RATIO", "ALPHA"]

#: Smallest noise ratio between two groups that is weighted. Equal weights on two equal groups of
#: variance ratio rho inflate the variance of a parameter both determine by (1 + rho)^2 / (4 rho)
#: over weighted least squares: 17 % at a noise ratio of 1.5, 56 % at 2, 3.2x at 8. Below it a
#: weight gains little; the test below decides whether a ratio is the instruments' at all (on 200
#: simulated machines of equal noise the groups' ratios to the largest spread over 0.39-2.14 for
#: groups of one run, 0.48-1.55 for the diagonals and 0.60-1.52 for the straightness components,
#: as their degrees of freedom allow, and the test weighted none).
MIN_NOISE_RATIO = 1.5
#: Largest noise ratio weighted as such; beyond it the weight stays at this ratio. At 100x the
#: information per row, fine rows resolve what the straightness-only parametrisation (knots at
#: the straightness targets) cannot follow between the targets: with body diagonals 40x finer
#: than the straightness optics (0.02 against 0.8 um) a free sinusoid took that on 2 of 6 of the
#: other tool's machines and two squareness angles of 0.02-0.06 urad on a third; at 8x and 16x
#: all 12 were right.
MAX_NOISE_RATIO = 10.0
#: ... and differ from 1 significantly: the two-sided F test of the variance ratio (Gaussian
#: noise: F(dof_g, dof_ref), the repeatability's Satterthwaite dof), Bonferroni over the groups
#: compared, at this family-wise rate. A simulated campaign has ~15 groups, some of one run
#: (~10-30 dof): a fixed bound of 3 sds on the log ratio (with this module's first, sum-of-squares
#: repeatability) weighted a group on 5 of 200 machines of equal noise.
ALPHA = 0.001
#: Separator of a group's kind, condition and instrument in its key (a control character no v1
#: text holds).
GROUP_SEP = "\x1f"


def instrument_labels(values: np.ndarray) -> np.ndarray:
    """(m,) str: the ``instrument`` column's values, '' where missing (None, NaN, empty)."""
    v = np.asarray(values, dtype=object)
    missing = np.array([x is None or (isinstance(x, float) and not np.isfinite(x)) for x in v], dtype=bool)
    return np.where(missing, "", v.astype(str)).astype(str)


def group_key(kind: np.ndarray, cutting: np.ndarray, instrument: np.ndarray) -> np.ndarray:
    """(m,) str key of the noise group of runs (or rows) of ``kind`` (:func:`diagnosis.data.run_kind`),
    ``cutting`` (bool: condition == 'cutting') and ``instrument`` (:func:`instrument_labels`)."""
    cond = np.where(np.asarray(cutting, dtype=bool), "cutting", "no_load")
    return np.char.add(np.char.add(np.char.add(np.char.add(np.asarray(kind).astype(str), GROUP_SEP), cond), GROUP_SEP),
                       np.asarray(instrument).astype(str))


def instrument_groups(meas: Measurements, columns: Mapping[str, np.ndarray]) -> tuple[np.ndarray, list[dict]]:
    """``(group (R,) int, groups)``: each run's noise group and, per group, ``{"runs_kind":
    e.g. "straightness Z X", "condition": "no_load" | "cutting", "instrument": str | None,
    "runs": int}`` (module docstring; condition and instrument are the run's first row's)."""
    inst = np.full(meas.R, "")
    if "instrument" in columns:
        inst = instrument_labels(np.asarray(columns["instrument"], dtype=object)[meas.order[meas.starts]])
    uniq, gid = np.unique(group_key(meas.run_kind, meas.cutting[meas.starts], inst), return_inverse=True)
    groups = []
    for g, key in enumerate(uniq):
        kind, c, i = str(key).split(GROUP_SEP, 2)
        groups.append({"runs_kind": kind, "condition": c, "instrument": i or None, "runs": int(np.sum(gid == g))})
    return gid.astype(np.int64), groups


def noise_weights(meas: Measurements, columns: Mapping[str, np.ndarray],
                  skip_runs: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray, list[dict]]:
    """``(run_weight (R,) or None, group (R,) int, report)``: the weight of each run's rows (module
    docstring; None when every group keeps weight 1), its group (:func:`instrument_groups`) and,
    per group, ``{"runs_kind", "condition", "instrument", "runs", "n_points", "repeatability_um",
    "dof", "weight", "reference"}`` (``repeatability_um`` None
    where no target is visited twice; ``reference``: the group the others are compared with, the
    one with the most points among those with a repeatability). ``skip_runs``: run indices (R)
    whose passes differ beyond noise (the reading-error screen's ``not_isolated_runs``), left out
    of the estimate."""
    gid, groups = instrument_groups(meas, columns)
    G = len(groups)
    rep = repeatability(meas.run, meas.s_mm, meas.y_um, meas.travel == "forward", gid[meas.run], G,
                        skip_runs=skip_runs)
    weight = np.ones(G)
    known = np.flatnonzero(np.isfinite(rep.sigma_um) & (rep.sigma_um > 0) & (rep.dof > 0))
    if known.size >= 2:
        ref = known[np.argmax(rep.n_points[known])]
        other = known[known != ref]
        ratio = rep.sigma_um[other] / rep.sigma_um[ref]
        F = ratio**2
        p = 2.0 * np.minimum(f_dist.sf(F, rep.dof[other], rep.dof[ref]), f_dist.cdf(F, rep.dof[other], rep.dof[ref]))
        differs = (np.abs(np.log(ratio)) > np.log(MIN_NOISE_RATIO)) & (p < ALPHA / other.size)
        weight[other[differs]] = np.clip(1.0 / ratio[differs], 1.0 / MAX_NOISE_RATIO, MAX_NOISE_RATIO)
    ref_g = ref if known.size >= 2 else -1
    report = [{**grp, "n_points": int(rep.n_points[g]),
               "repeatability_um": float(rep.sigma_um[g]) if np.isfinite(rep.sigma_um[g]) else None,
               "dof": float(rep.dof[g]), "weight": float(weight[g]), "reference": bool(g == ref_g)}
              for g, grp in enumerate(groups)]
    if np.all(weight == 1.0):
        return None, gid, report
    return weight[gid], gid, report


def residual_by_run(meas: Measurements, r_um: np.ndarray, leverage: np.ndarray | None = None):
    """``(ss (R,), dof (R,))``: each run's sum of squared residuals ``r_um`` (n,), um^2, and its
    residual dof, its points less its nuisance parameters (less its rows' leverages h_ii, (n,),
    when given)."""
    dof = (meas.counts - meas.nuisance_per_run).astype(float)
    if leverage is not None:
        dof = dof - np.bincount(meas.run, weights=leverage, minlength=meas.R)
    return np.bincount(meas.run, weights=r_um**2, minlength=meas.R), dof


def one_pass_groups(report: list[dict], group: np.ndarray) -> list[int]:
    """Groups of :func:`noise_weights`' ``report`` with rows but no repeatability (every run of
    them measured once at its targets) whose noise :func:`one_pass_weights` has not yet estimated."""
    return [g for g, grp in enumerate(report)
            if grp["repeatability_um"] is None and "residual_noise_um" not in grp and np.any(group == g)]


def one_pass_weights(meas: Measurements, r_um: np.ndarray, leverage: np.ndarray, report: list[dict],
                     group: np.ndarray):
    """Weights of the groups measured once at their targets, from a fitted model's residual.

    A group of one-pass runs (forward only) has no repeatability and keeps weight 1 in the first
    fit; body diagonals measured forward only by a 4x noisier instrument then weigh as much as
    the straightness optics, and ``noise_um`` blends the two (0.41-0.47 against 0.3 um on the
    other tool's campaigns). Once a model with the effects it found is fitted, such a group's
    residual is its noise: ``sigma_g^2 = RSS_g / (n_g - nuisance_g - sum_g h_ii)`` (h_ii the fit's
    leverages: the share of the model's edf the group's rows carry; Ruppert, Wand & Carroll 2003
    §3.14 per group), with that many dof, tested against the reference group's
    repeatability by the same rule as :func:`noise_weights` (ratio beyond
    :data:`MIN_NOISE_RATIO`, two-sided F test at :data:`ALPHA`, Bonferroni over these groups).
    Residual-based on purpose only here, after the effects are in: before, a squareness the model
    lacks would raise the diagonals' residual and weight down the rows that show it.

    ``r_um`` (n,) the residual in um; ``leverage`` (n,) each row's h_ii (needed on the rows of
    :func:`one_pass_groups` only); ``report``, ``group`` (R,) of :func:`noise_weights`.
    Returns ``(run_weight (R,), report)`` with each such group's ``residual_noise_um``,
    ``residual_dof`` and ``weight``, or None when no group is weighted anew (none measured once,
    no reference, or none differs; a group already estimated so is not estimated again).
    """
    ref = [g for g, grp in enumerate(report) if grp["reference"]]
    one = one_pass_groups(report, group)
    if not ref or not one:
        return None
    sig_ref, dof_ref = report[ref[0]]["repeatability_um"], report[ref[0]]["dof"]
    ss_run, dof_run = residual_by_run(meas, r_um, leverage)
    new = [dict(grp) for grp in report]
    changed = False
    for g in one:
        runs = group == g
        dof = float(dof_run[runs].sum())
        if dof < 1:
            continue
        sig = float(np.sqrt(ss_run[runs].sum() / dof))
        ratio = sig / sig_ref
        F = ratio**2
        p = 2.0 * min(f_dist.sf(F, dof, dof_ref), f_dist.cdf(F, dof, dof_ref))
        new[g]["residual_noise_um"], new[g]["residual_dof"] = sig, dof
        if abs(np.log(ratio)) > np.log(MIN_NOISE_RATIO) and p < ALPHA / len(one):
            new[g]["weight"] = float(np.clip(1.0 / ratio, 1.0 / MAX_NOISE_RATIO, MAX_NOISE_RATIO))
            changed = True
    if not changed:
        return None
    return np.array([grp["weight"] for grp in new])[group], new
