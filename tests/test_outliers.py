"""The isolated-reading-error screen (fitting.outliers): what it flags, and what it must not."""

import numpy as np
import pytest
from scipy.signal import lfilter

from fitting.outliers import screen_outliers


def _runs(rng, n_runs=40, n_targets=25, passes=2, noise_um=0.4, span_mm=2000.0, jitter_mm=0.0, far_noise_um=None,
          run_noise_um=None, lag1=0.0):
    """(run, s_mm, y_um, forward) of bidirectional runs in time order: each run a random smooth
    shape over uneven targets, its passes alternating forward / reverse (``passes`` of them: ten
    are ISO 230-2's five cycles). ``far_noise_um``: the noise grows along the beam from
    ``noise_um`` at s = 0 to this at s = span, as sqrt(a^2 + (b s)^2) (turbulence over a longer
    air path). ``run_noise_um`` (lo, hi): each run's noise drawn from U(lo, hi) instead (each
    set-up its own air and alignment). ``lag1``: the noise AR(1) of that lag-1 reading to
    reading along each run in time order (air that changes over minutes), of the same sd."""
    far = noise_um if far_noise_um is None else far_noise_um
    run, s, y, fw = [], [], [], []
    for r in range(n_runs):
        t = np.sort(rng.uniform(0, span_mm, n_targets))
        a, w, ph = rng.uniform(2, 20), rng.uniform(200, 900), rng.uniform(0, 6)
        if run_noise_um is not None:
            noise_um = far = rng.uniform(*run_noise_um)
        ar = None
        if lag1:  # unit-variance AR(1) over the run's readings in time order, started stationary
            innovation = rng.standard_normal(passes * n_targets) * np.sqrt(1 - lag1**2)
            innovation[0] /= np.sqrt(1 - lag1**2)
            ar = lfilter([1.0], [1.0, -lag1], innovation)
        for p in range(passes):
            tt = t if p % 2 == 0 else t[::-1]
            tt = tt + rng.uniform(-jitter_mm, jitter_mm, tt.size)
            run.append(np.full(tt.size, r))
            s.append(tt)
            sd = noise_um * np.sqrt(1.0 + ((far / noise_um) ** 2 - 1.0) * (tt / span_mm) ** 2)
            e = rng.standard_normal(tt.size) if ar is None else ar[p * tt.size:(p + 1) * tt.size]
            y.append(a * np.sin(tt / w + ph) + sd * e)
            fw.append(np.full(tt.size, p % 2 == 0))
    return np.concatenate(run), np.concatenate(s), np.concatenate(y), np.concatenate(fw)


@pytest.mark.parametrize("passes,n_runs", [(2, 40), (3, 25), (10, 12)])
def test_clean_machines_flag_nothing_at_the_stated_rate(passes, n_runs):
    """200 clean machines (2 000-3 000 points each, 0.3 mm scatter about the targets): at the
    family-wise rate fitting.outliers.ALPHA (0.1 %) more than 3 with a flag has probability
    5e-5 (binomial). Measured: none of the 600 (before each row's deviation was read at its
    pass line's leverage, 0, 1 and 2: a row left out of its line came out up to 1.3 times
    its z)."""
    rng = np.random.default_rng(0)
    hit = sum(screen_outliers(*_runs(rng, n_runs=n_runs, passes=passes, jitter_mm=0.3)).flagged.any()
              for _ in range(200))
    assert hit <= 3


@pytest.mark.parametrize("passes,n_runs", [(2, 40), (3, 25), (10, 12)])
def test_noise_growing_along_the_beam_is_not_taken_for_reading_errors(passes, n_runs):
    """Noise 0.2 um at the laser's end growing to 0.8 um at the far end, as turbulence over a
    longer air path does: with one scale per group, 183-200 of 200 clean machines had flagged
    points (986-1 561 in all, at the far end); the group's profile along the travel leaves 1-5,
    within the clean rate of the test above. A 4 um reading error near the laser (on the
    group's scale there) and a 9 um one at the far end (on the profile's) are still found: 375-397
    of the 400."""
    rng = np.random.default_rng(10)
    hit = found = 0
    for _ in range(200):
        run, s, y, fw = _runs(rng, n_runs=n_runs, passes=passes, noise_um=0.2, far_noise_um=0.8, jitter_mm=0.3)
        hit += screen_outliers(run, s, y, fw).flagged.any()
        near, far = np.flatnonzero(s < 300.0)[5], np.flatnonzero(s > 1800.0)[5]
        y[near] += 4.0
        y[far] -= 9.0
        flagged = screen_outliers(run, s, y, fw).flagged
        found += int(flagged[near]) + int(flagged[far])
    assert hit <= 8
    assert found >= 0.9 * 400


@pytest.mark.parametrize("passes,n_runs,most_hit,least_found", [(2, 40, 8, 143), (3, 25, 8, 158)])
def test_runs_of_unlike_noise_in_one_group_keep_most_of_their_own_scale(passes, n_runs, most_hit, least_found):
    """Each run its own noise, U(0.2, 0.8) um (each set-up its own air and alignment): a run
    noisier than the group's MAD but not by 3 of its sampling sds was held to the group's scale,
    and its chance tails were flagged on 58 (two passes) and 34 (three) of 200 clean machines.
    Each run's scale shrunk toward its group's by the spread the runs show (James-Stein) leaves
    18 and 10 (binomial sd ~4), and reading each row's deviation at its pass line's leverage
    (fitting.outliers._standardized) 3 and 3. A 5 um reading error is found in 149 and 165 of
    200 (163 and 180 before the shrinkage, 159 and 176 before the leverage: a z that came out
    up to 1.3 times too large at a pass's end found more errors and flagged more clean rows)."""
    rng = np.random.default_rng(0)
    hit = found = 0
    for _ in range(200):
        run, s, y, fw = _runs(rng, n_runs=n_runs, passes=passes, jitter_mm=0.3, run_noise_um=(0.2, 0.8))
        hit += screen_outliers(run, s, y, fw).flagged.any()
        y[77] += 5.0
        found += int(screen_outliers(run, s, y, fw).flagged[77])
    assert hit <= most_hit
    assert found >= least_found


def test_each_deviation_is_read_at_its_pass_lines_leverage():
    """z of clean five-cycle runs is standard normal: sd 1 within 0.03, kurtosis 3 within 0.1
    (sampling sds over these 11 860 rows 0.007 and 0.045). A row left out of its pass's line
    (beyond 3 sd) deviates from it by sigma^2 (1 + h), the rows that drew it by sigma^2 (1 - h);
    read at one scale, the kurtosis was 3.26 (now 3.01) and the largest |z| 4.2 (now 3.8): a
    Gaussian row 3.5 sd off at a pass's end of 15 rows came out at z 4.6."""
    rng = np.random.default_rng(4)
    z = np.concatenate([screen_outliers(*_runs(rng, n_targets=15, passes=10, span_mm=1000.0, jitter_mm=0.3)).z
                        for _ in range(2)])
    z = z[np.isfinite(z)]
    assert z.size > 0.98 * 2 * 40 * 150  # a few targets closer than the scatter are not tested
    assert abs(z.std() - 1.0) < 0.03
    assert abs(np.mean(z**4) / np.mean(z**2) ** 2 - 3.0) < 0.1


@pytest.mark.parametrize("lag1,most_hit", [(0.0, 3), (0.7, 12)])
def test_noise_correlated_in_time_on_five_cycle_runs_is_not_reading_errors(lag1, most_hit):
    """200 clean machines of 12 five-cycle runs: with white noise none has a flag, with AR(1)
    noise of lag-1 0.7 seven (before the leverage: 9 and 36; the diagnosis reported 5 false
    reading errors in 8 such campaigns). A 4 um reading error at 0.4 um noise is found wherever
    tested (194 of 200: random targets closer than the scatter are not)."""
    rng = np.random.default_rng(3)
    hit = found = tested = 0
    for _ in range(200):
        run, s, y, fw = _runs(rng, 12, 15, 10, span_mm=1000.0, jitter_mm=0.3, lag1=lag1)
        hit += screen_outliers(run, s, y, fw).flagged.any()
        y[95] += 4.0
        sc = screen_outliers(run, s, y, fw)
        found += int(sc.flagged[95])
        tested += int(np.isfinite(sc.z[95]))  # not where two random targets are closer than the scatter
    assert hit <= most_hit
    assert found == tested >= 190


def test_reading_errors_are_flagged_with_their_size_and_nothing_else():
    """Three reading errors of 3-15 um at 0.4 um noise: with two passes both points of each
    target are flagged, each deviating from the other by the error (within 4 noise sd); no other point."""
    rng = np.random.default_rng(1)
    run, s, y, fw = _runs(rng)
    idx = np.array([17, 613, 1405])
    size = np.array([15.0, -6.0, 3.5])
    y[idx] += size
    sc = screen_outliers(run, s, y, fw)
    flagged = np.flatnonzero(sc.flagged)
    assert flagged.size == 6
    for i, v in zip(idx, size):
        twin = np.flatnonzero((run == run[i]) & (fw != fw[i]) & (np.abs(s - s[i]) < 1e-9))
        assert set(flagged) >= {i, int(twin[0])}
        assert sc.deviation_um[i] == pytest.approx(v, abs=4 * 0.4 * np.sqrt(2))
        assert sc.deviation_um[twin[0]] == pytest.approx(-v, abs=4 * 0.4 * np.sqrt(2))
    assert sc.n_tested == y.size and sc.n_runs_tested == 40
    assert 5.0 < sc.threshold_z < 5.3  # two-sided Bonferroni over 2 000 points at 0.1 %


def test_with_five_cycles_only_the_wrong_reading_is_flagged():
    """ISO 230-2's five bidirectional cycles in one set-up (ten passes): the target's median is
    the other nine readings, so only the wrong one is flagged, at its full size."""
    rng = np.random.default_rng(2)
    run, s, y, fw = _runs(rng, n_runs=12, passes=10, jitter_mm=0.3)
    i = 1234
    y[i] -= 4.0
    sc = screen_outliers(run, s, y, fw)
    assert np.flatnonzero(sc.flagged).tolist() == [i]
    assert sc.deviation_um[i] == pytest.approx(-4.0, abs=0.6)


def test_reversal_drift_and_rounding_are_not_reading_errors():
    """What a pass may carry as a whole is no reading error: a reversal of 8 um (a constant per
    pass), a drift of 3 um over the run (a line in time), errors written to 0.1 um at 0.05 um
    noise (most pairs agree exactly, the MAD is 0)."""
    rng = np.random.default_rng(3)
    run, s, y, fw = _runs(rng, noise_um=0.05)
    order_in_run = np.concatenate([np.arange(50)] * 40)
    y = y + np.where(fw, 4.0, -4.0) + 3.0 * order_in_run / 49
    y = np.round(y, 1)
    sc = screen_outliers(run, s, y, fw)
    assert not sc.flagged.any()


def test_passes_that_differ_systematically_are_not_reading_errors_and_one_pass_runs_are_not_tested():
    """A run whose reverse pass differs from its forward one along the whole travel (a hysteresis
    that changes with position, outside the vocabulary) has its own, larger scale and nothing
    flagged; one whose passes differ over a stretch of five targets (20 % of its points) is
    listed as not isolated, nothing flagged; runs measured forward only are not tested."""
    rng = np.random.default_rng(4)
    run, s, y, fw = _runs(rng)
    everywhere = (run == 7) & ~fw
    y[everywhere] += 6.0 * np.sin(s[everywhere] / 80.0)
    r9 = np.flatnonzero(run == 9)
    stretch = r9[np.argsort(s[r9])][20:30]  # five targets, both passes
    y[stretch] += np.where(fw[stretch], 3.0, -3.0)
    sc = screen_outliers(run, s, y, fw)
    assert not sc.flagged.any()
    assert sc.not_isolated_runs.tolist() == [9]
    keep = fw
    one = screen_outliers(run[keep], s[keep], y[keep] + 50.0 * (np.arange(keep.sum()) == 10), fw[keep])
    assert one.n_tested == 0 and not one.flagged.any()


@pytest.mark.parametrize("step_um,noise_um", [(1.0, 0.3), (0.1, 0.03)])
def test_errors_rounded_coarser_than_the_noise_are_not_reading_errors(step_um, noise_um):
    """A tool that writes error_um to 1 um (or 0.1 um) from a laser three times finer: most
    passes agree to the digit (MAD 0) and some differ by two steps. That is rounding, not a
    reading error: before the rounding term in the scale, 94 of 100 such clean machines had
    flags; now at most 3. A reading five steps off is still found in most of them."""
    rng = np.random.default_rng(9)
    hit = found = 0
    for _ in range(100):
        run, s, y, fw = _runs(rng, noise_um=noise_um)
        y = np.round(y / step_um) * step_um
        hit += screen_outliers(run, s, y, fw).flagged.any()
        y[100] += 5 * step_um
        found += screen_outliers(run, s, y, fw).flagged[100]
    assert hit <= 3 and found >= 70


@pytest.mark.parametrize("passes,n_targets,jitter_mm", [(2, 25, 0.0), (5, 11, 0.3), (10, 8, 0.0)])
def test_repeatability_of_each_group_is_its_noise_whatever_the_passes_reversal_drift_and_warm_up(
        passes, n_targets, jitter_mm):
    """Two groups of runs at 0.5 and 0.1 um on smooth shapes of 2-20 um, each pass with its own
    reversal (up to 3 um), drift (a line of up to 2 um along it) and thermal change (a smooth
    wave of up to 2 um, as when the run warms while measured): 100 machines, the mean estimate
    within 3 % of each group's noise (sampling sd of the mean ~1 %) and its spread within 25 % of
    1 / sqrt(2 dof) (Satterthwaite's); one-pass runs enter no group, whose sigma is then nan."""
    from fitting.outliers import repeatability

    rng = np.random.default_rng(5)
    est, dofs = [], []
    for _ in range(100):
        run, s, y, fw = _runs(rng, n_runs=12, n_targets=n_targets, passes=passes, noise_um=1.0, jitter_mm=jitter_mm)
        grp = (run >= 6).astype(int)
        pid = np.cumsum(np.r_[True, (fw[1:] != fw[:-1]) | (run[1:] != run[:-1])])
        k = pid.max() + 1
        y = y * np.where(grp == 0, 0.5, 0.1)  # the shapes scale too: what matters is that they cancel
        y = (y + rng.uniform(-3, 3, k)[pid] + rng.uniform(-1e-3, 1e-3, k)[pid] * s
             + rng.uniform(-2, 2, k)[pid] * np.sin(s / 700.0 + rng.uniform(0, 6, 12)[run]))
        rp = repeatability(run, s, y, fw, grp, 3)
        est.append(rp.sigma_um[:2])
        dofs.append(rp.dof[:2])
        assert np.isnan(rp.sigma_um[2]) and rp.dof[2] == 0 and rp.n_runs.tolist() == [6, 6, 0]
    est, dof = np.array(est), np.array(dofs)
    assert est.mean(axis=0) == pytest.approx([0.5, 0.1], rel=0.03)
    # the degrees of freedom say how far one estimate strays: its sd is ~1 / sqrt(2 dof); they
    # are fewer than the (n_targets - 2) (passes - 1) per run of independent residuals
    assert np.all(dof < 6 * (n_targets - 2) * (passes - 1))
    rel_sd = est.std(axis=0) / est.mean(axis=0)
    assert rel_sd == pytest.approx(1.0 / np.sqrt(2.0 * dof.mean(axis=0)), rel=0.25)
    one = repeatability(np.zeros(5), np.arange(5.0), np.zeros(5), np.ones(5, bool), np.zeros(5, int), 1)
    assert np.isnan(one.sigma_um[0]) and one.n_points[0] == 0


def _one_pass_residuals(rng, n_kinds=6, runs_per_kind=6, n_targets=25, noise_um=0.4, span_mm=2000.0):
    """(run, s_mm, r_um, forward, kind) of runs measured once (forward) at their kind's targets:
    a residual of noise plus a smooth shape of each run (an effect the model lacks, up to 3 um
    over 1-3 waves of the travel)."""
    run, s, r, kind = [], [], [], []
    for k in range(n_kinds):
        t = np.sort(rng.uniform(0, span_mm, n_targets))
        for j in range(runs_per_kind):
            a, w, ph = rng.uniform(0, 3), rng.uniform(span_mm / 6, span_mm / 2), rng.uniform(0, 6)
            run.append(np.full(t.size, k * runs_per_kind + j))
            s.append(t)
            r.append(a * np.sin(t / w + ph) + rng.normal(0, noise_um, t.size))
            kind.append(np.full(t.size, k))
    run, s, r, kind = map(np.concatenate, (run, s, r, kind))
    return run, s, r, np.ones(r.size, dtype=bool), kind


def test_one_pass_reading_errors_are_found_against_their_neighbours_and_shared_features_kept():
    """Runs measured once: three wrong readings (15, -8 and 5 um at 0.4 um noise; one the first
    point of its run) are the only rows flagged, each within 4 sds of its size; a 4 um feature at
    one target shared by two runs of one kind (a load's support point in both cutting runs) is
    not flagged, nor the smooth shapes of up to 3 um that each run carries; 200 clean machines
    have a flag in at most 8 (measured: none)."""
    from fitting.outliers import isolated_readings

    rng = np.random.default_rng(11)
    hit = 0
    for _ in range(200):
        hit += isolated_readings(*_one_pass_residuals(rng))[0].any()
    assert hit <= 8
    run, s, r, fw, kind = _one_pass_residuals(rng)
    idx = np.array([30, 75 + 12, 25 * 20])  # run 1 (interior), run 3 (interior), run 20 (its first point)
    size = np.array([15.0, -8.0, 5.0])
    r[idx] += size
    shared = np.flatnonzero(((run == 7) | (run == 9)) & (np.abs(s - s[25 * 7 + 10]) < 1e-9))
    r[shared] += 4.0
    flagged, dev, z, t_z = isolated_readings(run, s, r, fw, kind)
    assert sorted(np.flatnonzero(flagged)) == sorted(idx)
    ends = np.array([False, False, True])  # an end's difference uses the two beyond: sd sqrt(6), not sqrt(1.5)
    assert np.all(np.abs(dev[idx] - size) <= 4 * 0.4 * np.where(ends, np.sqrt(6.0), np.sqrt(1.5)))
    assert 4.5 < t_z < 5.0  # two-sided Bonferroni over 900 points at 0.1 %
