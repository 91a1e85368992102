"""Unit tests of fitting/ on synthetic arrays (no simulator)."""

import json

import numpy as np
import pytest

import fitting
from fitting import (
    ComponentData,
    ComponentFit,
    PiecewisePoly,
    SpatialModel,
    fit_component,
    fit_machine,
    straightness_ls,
    straightness_minimum_zone,
    table1_stats,
    volumetric_error,
)
from fitting.methods import initial_control_points


def lsline(p, v):
    b, a = np.polyfit(p, v, 1)
    return a, b


def zero_line(f, p):
    """f minus its least-squares line at positions p (the reporting convention)."""
    a, b = lsline(p, f(p))
    return lambda q: f(q) - a - b * np.asarray(q)


def make_data(f, x, lines, sigma=0.0, seed=0, name="XZ", passes=("f", "r")):
    rng = np.random.default_rng(seed)
    P, E, R, F = [], [], [], []
    for r, (a, b) in enumerate(lines):
        for ps in passes:
            xx = x if ps == "f" else x[::-1]
            P.append(xx)
            E.append(f(xx) + a + b * xx + sigma * rng.standard_normal(xx.size))
            R.append(np.full(xx.size, r))
            F.append(np.full(xx.size, ps == "f"))
    return ComponentData(np.concatenate(P), np.concatenate(E), np.concatenate(R), np.concatenate(F), name=name)


LINES = [(5.0, 0.01), (-3.0, -0.004), (12.0, 0.002)]


# ------------------------------------------------------------------ exact recovery
def test_poly7_exact_recovery_and_setup_lines():
    x = np.linspace(-700.0, 2300.0, 41)  # negative origin
    s = lambda p: (p - 800.0) / 1500.0
    f0 = lambda p: 30 * s(p) ** 7 - 12 * s(p) ** 4 + 5 * s(p) ** 2
    f = zero_line(f0, np.concatenate([x, x]))
    fit = fit_component(make_data(f, x, LINES), "poly7")
    q = np.linspace(-700, 2300, 777)
    assert np.max(np.abs(fit.evaluate(q) - f(q))) < 1e-8
    assert np.allclose(fit.setup_lines, np.array(LINES), atol=1e-9)
    assert fit.stats["max_residual_um"] < 1e-8


def test_linear_exact_at_targets_uneven_spacing():
    rng = np.random.default_rng(3)
    x = np.sort(np.concatenate([[0.0, 3000.0], rng.uniform(0, 3000, 30)]))
    vals = rng.normal(0, 10, x.size)
    a, b = lsline(x, vals)
    vals = vals - a - b * x
    f = lambda p: np.interp(p, x, vals)
    fit = fit_component(make_data(f, x, LINES), "linear")
    assert np.max(np.abs(fit.evaluate(x) - vals)) < 1e-9
    mid = (x[1:] + x[:-1]) / 2
    assert np.max(np.abs(fit.evaluate(mid) - f(mid))) < 1e-9
    assert np.allclose(fit.setup_lines, LINES, atol=1e-10)


def test_lsq_exact_on_noiseless_data():
    # noiseless: GCV drives lambda -> 0, the limit is the minimum-curvature (natural) spline
    # interpolating the targets, so the fit is exact at every target and the lines exact
    rng = np.random.default_rng(8)
    x = np.sort(np.r_[0.0, 4000.0, rng.uniform(0, 4000, 31)])
    f = zero_line(lambda p: 2e-9 * (p - 1000) ** 3 + 3 * np.sin(p / 250), np.concatenate([x, x]))
    fit = fit_component(make_data(f, x, LINES), "lsq")
    assert np.max(np.abs(fit.evaluate(x) - f(x))) < 1e-6
    assert np.allclose(fit.setup_lines, LINES, atol=1e-8)
    assert fit.stats["max_residual_um"] < 1e-6


def test_lsq_noiseless_smooth_shape_close():
    x = np.linspace(0.0, 3000.0, 61)
    f = zero_line(lambda p: 20 * np.sin(2 * np.pi * p / 1700) + 5 * np.cos(2 * np.pi * p / 400), np.r_[x, x])
    fit = fit_component(make_data(f, x, LINES), "lsq")
    assert np.max(np.abs(fit.evaluate(x) - f(x))) < 1e-6
    q = np.linspace(300, 2700, 999)
    # interior: cubic interpolation error of a 5 um, 400 mm sinusoid on 50 mm knots,
    # (2 pi 50/400)^4 * 5/384 ~ 5e-3 um; the first/last intervals carry the natural end
    # condition f'' = 0 of the roughness penalty (~ f''(end) h^2 / 16 ~ 0.2 um here)
    assert np.max(np.abs(fit.evaluate(q) - f(q))) < 0.02
    assert np.allclose(fit.setup_lines[:, 0], [l[0] for l in LINES], atol=0.05)


# ------------------------------------------------------------------ joint set-up lines
def test_joint_lines_with_partial_runs():
    """Overlapping runs over different stretches: per-run detrending would be wrong, the joint fit is exact."""
    f = zero_line(lambda p: 1e-6 * (p - 3000) ** 2 + 4 * np.sin(p / 900), np.linspace(0, 6000, 121))
    x_all = np.linspace(0, 6000, 121)
    segs = [x_all[:61], x_all[40:101], x_all[80:]]
    lines = [(4.0, 0.02), (-8.0, 0.005), (2.0, -0.01)]
    P, E, R, F = [], [], [], []
    for r, (xs, (a, b)) in enumerate(zip(segs, lines)):
        for fw in (True, False):
            P.append(xs); E.append(f(xs) + a + b * xs); R.append(np.full(xs.size, 7 + 3 * r)); F.append(np.full(xs.size, fw))
    d = ComponentData(np.concatenate(P), np.concatenate(E), np.concatenate(R), np.concatenate(F), "XY")
    fit = fit_component(d, "linear")
    # the reference line is that of f at the measured positions (with multiplicity)
    a0, b0 = lsline(d.position_mm, f(d.position_mm))
    expect = np.array(lines) + [a0, b0]
    assert np.allclose(fit.setup_lines, expect, atol=1e-9)
    assert list(fit.run_labels) == [7, 10, 13]
    assert np.max(np.abs(fit.residual_um(d))) < 1e-9


# ------------------------------------------------------------------ noise
@pytest.mark.parametrize("sigma,seed", [(0.5, 1), (2.0, 2), (0.2, 3)])
def test_noise_estimate_within_15pct(sigma, seed):
    x = np.linspace(0.0, 3000.0, 41)
    f = lambda p: 20 * np.sin(2 * np.pi * p / 1700) + 5 * np.cos(2 * np.pi * p / 400)
    d = make_data(f, x, LINES, sigma=sigma, seed=seed)
    for m in ("lsq", "bspline", "poly7", "linear"):
        fit = fit_component(d, m)
        assert abs(fit.noise_um / sigma - 1) < 0.15, (m, fit.noise_um)
    assert abs(fit.stats["noise_replicate_um"] / sigma - 1) < 0.15


def test_lsq_reaches_noise_floor_not_noise():
    rng = np.random.default_rng(11)
    x = np.sort(np.concatenate([[0, 2000], rng.uniform(0, 2000, 200)]))  # uneven spacing
    f = zero_line(lambda p: 15 * np.exp(-((p - 700) / 60) ** 2) + 0.004 * (p - 1000) ** 2 / 100, np.r_[x, x])
    sigma = 0.5
    d = make_data(f, x, LINES[:2], sigma=sigma, seed=5)
    fit = fit_component(d, "lsq")
    # residual sd at the noise level (not below: noise not fitted; not above: shape followed)
    assert 0.85 * sigma < fit.stats["residual_sd_um"] < 1.15 * sigma
    q = np.linspace(0, 2000, 2001)
    err = fit.evaluate(q) - f(q)
    assert np.sqrt(np.mean(err**2)) < 0.5 * sigma  # averages 4 observations per target and more


def test_lsq_gap_and_small_n():
    x = np.r_[np.linspace(0, 800, 9), np.linspace(2200, 3000, 9)]  # 1400 mm gap
    f = zero_line(lambda p: 3e-9 * (p - 1500) ** 3, np.r_[x, x])
    fit = fit_component(make_data(f, x, LINES[:1], sigma=0.0), "lsq")
    # noiseless limit = the natural cubic spline through the targets, across the gap too
    from scipy.interpolate import CubicSpline

    nat = CubicSpline(x, f(x), bc_type="natural")
    q = np.linspace(0, 3000, 301)
    assert np.max(np.abs(fit.evaluate(q) - nat(q))) < 1e-5


# ------------------------------------------------------------------ bspline (paper)
def test_bspline_eps_rule_and_initial_points():
    x = np.linspace(0.0, 14000.0, 141)
    f = lambda p: 60 * np.sin(p / 1500) + 25 * np.sin(p / 400 + 1) + 0.8e-6 * (p - 7000) ** 2
    d = make_data(f, x, LINES[:1], sigma=0.3, seed=4)
    for eps in (9.0, 3.0, 1.0):
        fit = fit_component(d, "bspline", eps_um=eps)
        st = fit.stats
        assert st["n_initial_control_points"] == 10
        assert st["max_control_residual_um"] < eps
        assert st["n_control_points"] == 10 + st["iterations"]
        assert st["iterations"] > 0
    # tighter tolerance needs more control points
    n9 = fit_component(d, "bspline", eps_um=9.0).stats["n_control_points"]
    n1 = fit_component(d, "bspline", eps_um=1.0).stats["n_control_points"]
    assert n1 > n9


def test_initial_control_points_are_ends_and_top_curvature_maxima():
    x = np.arange(21.0) * 100
    e = np.zeros(21)
    spikes = {3: 5.0, 6: 9.0, 9: 2.0, 12: 7.0, 15: 1.0, 17: 4.0}
    for i, v in spikes.items():
        e[i] = v
    sel = initial_control_points(x, e, n_lmc=4)
    # the 4 largest spikes (6, 12, 3, 17) + ends
    assert list(sel) == [0, 3, 6, 12, 17, 20]


# ------------------------------------------------------------------ serialisation
@pytest.mark.parametrize("method", ["lsq", "bspline", "poly7", "linear"])
def test_round_trip_exact(method):
    x = np.linspace(-500, 2500, 31)
    d = make_data(lambda p: 10 * np.sin(p / 300), x, LINES[:2], sigma=0.4, seed=9)
    fit = fit_component(d, method)
    s = json.dumps(fit.to_dict())
    back = ComponentFit.from_dict(json.loads(s))
    assert back == fit
    q = np.linspace(-600, 2600, 100)
    assert np.array_equal(back.evaluate(q), fit.evaluate(q))


# ------------------------------------------------------------------ errors
def test_too_few_points_message():
    x = np.linspace(0, 1000, 5)
    d = make_data(lambda p: 0 * p, x, LINES[:1])
    with pytest.raises(ValueError, match=r"component XZ: method 'poly7' needs at least 8 distinct positions, got 5"):
        fit_component(d, "poly7")
    d2 = ComponentData(np.r_[x, [0.0, 1.0]], np.zeros(7), np.r_[np.zeros(5, int), [1, 1]], np.ones(7, bool), "YX")
    with pytest.raises(ValueError, match=r"component YX: run 1 has 2 distinct positions"):
        fit_component(d2, "lsq")


def test_nan_refused_with_index():
    x = np.linspace(0, 1000, 11)
    e = np.zeros(11)
    e[4] = np.nan
    with pytest.raises(ValueError, match=r"component ZY: error_um is not finite at index 4"):
        ComponentData(x, e, np.zeros(11, int), np.ones(11, bool), "ZY")


def test_unknown_method():
    d = make_data(lambda p: 0 * p, np.linspace(0, 1, 10), LINES[:1])
    with pytest.raises(ValueError, match="unknown fitting method 'cubic'"):
        fit_component(d, "cubic")


# ------------------------------------------------------------------ spatial model
def _const_fit(name, lo, hi, slope):
    x = np.linspace(lo, hi, 21)
    f = zero_line(lambda p: 1e-5 * (p - lo) ** 2, np.r_[x, x])
    return fit_component(make_data(f, x, LINES[:1], name=name), "poly7"), f


def test_spatial_superposition_hold_and_raise():
    fxz, gxz = _const_fit("XZ", 0, 2000, 0)
    fyz, gyz = _const_fit("YZ", -500, 1000, 0)
    m = SpatialModel({"XZ": fxz, "YZ": fyz})
    assert m.missing == ["XY", "YX", "ZX", "ZY"]
    x = np.array([100.0, 1500.0, 2500.0])
    y = np.array([0.0, -600.0, 900.0])
    dx, dy, dz = m.predict(x, y, np.zeros(3))
    assert np.all(dx == 0) and np.all(dy == 0)
    xe = np.clip(x, 0, 2000)
    ye = np.clip(y, -500, 1000)
    assert np.allclose(dz, gxz(xe) + gyz(ye), atol=1e-9)  # beyond travel: end value held
    with pytest.raises(ValueError, match=r"X = 2500 mm \(point 2\) is outside the measured travel \[0, 2000\] mm of component XZ"):
        m.with_outside("raise").predict(x, y, np.zeros(3))
    back = SpatialModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert np.array_equal(back.predict(x, y, 0 * x)[2], dz)


def test_spatial_terms_hook():
    @fitting.register_term("test_offset")
    class Offset:
        def __init__(self, dz_um):
            self.dz_um = dz_um

        def predict(self, x, y, z, state):
            k = 2.0 if state["condition"] == "cutting" else 1.0
            return 0 * x, 0 * x, np.full(x.shape, k * self.dz_um)

        def to_dict(self):
            return {"dz_um": self.dz_um}

        @classmethod
        def from_dict(cls, d):
            return cls(d["dz_um"])

    fxz, gxz = _const_fit("XZ", 0, 2000, 0)
    m = SpatialModel({"XZ": fxz}, terms=[Offset(3.0)])
    dz = m.predict([500.0], [0.0], [0.0], condition="cutting")[2]
    assert np.allclose(dz, gxz(500.0) + 6.0)
    back = SpatialModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert np.allclose(back.predict([500.0], [0.0], [0.0])[2], gxz(500.0) + 3.0)
    fitting.TERMS.pop("test_offset")


def test_piecewise_poly_matches_scipy_and_holds():
    from scipy.interpolate import CubicSpline

    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(-3000, 5000, 40))
    cs = CubicSpline(x, rng.normal(size=40))
    pp = PiecewisePoly.from_ppoly(cs)
    q = rng.uniform(x[0], x[-1], 100000)
    q = np.r_[q, x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)]
    q = np.clip(q, x[0], x[-1])
    assert np.max(np.abs(pp(q) - cs(q))) < 1e-11
    assert np.max(np.abs(pp(q, 1) - cs(q, 1))) < 1e-13
    assert pp(x[0] - 100.0) == pytest.approx(cs(x[0]), abs=1e-14)
    assert pp(x[-1] + 1e6) == pytest.approx(cs(x[-1]), abs=1e-14)


# ------------------------------------------------------------------ machine
def _columns(seed=0, one_pass_run=False, nan_at=None):
    rng = np.random.default_rng(seed)
    trav = {"X": (-200.0, 5800.0), "Y": (0.0, 3000.0), "Z": (-1500.0, 0.0)}
    cols = {k: [] for k in ["machine_id", "run_id", "test", "axis", "direction", "x_mm", "y_mm", "z_mm", "error_um", "travel"]}
    for c in fitting.COMPONENTS:
        lo, hi = trav[c[0]]
        p = np.linspace(lo, hi, 31)
        for r in range(2):
            passes = ("forward",) if (one_pass_run and c == "YZ" and r == 1) else ("forward", "reverse")
            for tv in passes:
                pp = p if tv == "forward" else p[::-1]
                e = 8 * np.sin(pp / 500.0) + 0.2 * rng.standard_normal(pp.size) + 3 * r + 0.002 * pp
                n = pp.size
                xyz = {"X": np.full(n, 10.0), "Y": np.full(n, 20.0), "Z": np.full(n, -30.0)}
                xyz[c[0]] = pp
                for k, v in (("machine_id", "M1"), ("run_id", f"{c}-{r}"), ("test", "straightness"),
                             ("axis", c[0]), ("direction", c[1]), ("travel", tv)):
                    cols[k] += [v] * n
                for a in "XYZ":
                    cols[f"{a.lower()}_mm"] += list(xyz[a])
                cols["error_um"] += list(e)
    # a diagonal run that must be ignored
    for k, v in (("machine_id", "M1"), ("run_id", "D1"), ("test", "diagonal"), ("axis", "XY"),
                 ("direction", "path"), ("travel", "forward")):
        cols[k] += [v] * 3
    for k in ("x_mm", "y_mm", "z_mm", "error_um"):
        cols[k] += [0.0, 1.0, 2.0]
    out = {k: np.array(v) for k, v in cols.items()}
    if nan_at is not None:
        out["error_um"][nan_at] = np.nan
    return out


def test_fit_machine_all_components_and_round_trip():
    cols = _columns()
    mf = fit_machine(cols, "lsq")
    assert list(mf.components) == list(fitting.COMPONENTS)
    assert mf.model.missing == []
    assert len(mf.run_ids) == 12 and "D1" not in mf.run_ids
    assert mf.stats["n_points"] == 6 * 2 * 2 * 31
    assert 0.15 < mf.noise_um < 0.25  # true 0.2
    assert mf.warnings == []
    d = json.loads(json.dumps(mf.to_dict()))
    back = fitting.MachineFit.from_dict(d)
    assert back.to_dict() == mf.to_dict()
    x = np.array([0.0, 5000.0])
    assert np.array_equal(back.model.predict(x, x / 2, -x / 5)[0], mf.model.predict(x, x / 2, -x / 5)[0])


def test_fit_machine_one_pass_warning_and_nan_error():
    mf = fit_machine(_columns(one_pass_run=True), "lsq")
    assert len(mf.warnings) == 1 and "component YZ: run 'YZ-1' has a forward pass only" in mf.warnings[0]
    cols = _columns()
    i = int(np.flatnonzero((cols["run_id"] == "ZX-1"))[5])
    cols["error_um"][i] = np.nan
    with pytest.raises(ValueError, match=rf"component ZX: error_um is nan at row {i} \(run 'ZX-1'\)"):
        fit_machine(cols)


# ------------------------------------------------------------------ evaluation
def test_minimum_zone_hand_example():
    p = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    e = np.array([0.0, 2.0, 0.0, 2.0, 0.0])
    # zone of slope 0: width 2 (any tilt widens it); LS line is e = 0.8, residuals -0.8..1.2 -> 2.0
    w, a, b = straightness_minimum_zone(p, e)
    assert w == pytest.approx(2.0) and b == pytest.approx(0.0) and a == pytest.approx(1.0)
    # a tilted example: points on y = x except a bump of 1 at x=1 and a dip of -1 at x=3
    p = np.arange(5.0)
    e = p + np.array([0.0, 1.0, 0.0, -1.0, 0.0])
    w, a, b = straightness_minimum_zone(p, e)
    # hull slopes: upper 1->4 has slope (4-2)/3 = 2/3; the zone of slope 2/3 has width 4/3 (hand)
    assert w == pytest.approx(4.0 / 3.0)
    assert b == pytest.approx(2.0 / 3.0)
    assert straightness_ls(p, e) == pytest.approx(1.6)  # LS line e = 0.6 p + 0.8: residuals -0.8, 0.6, -0.4, -1.2 +... P-V 1.6
    assert w <= straightness_ls(p, e)


def test_minimum_zone_never_exceeds_ls_random():
    rng = np.random.default_rng(2)
    for _ in range(50):
        p = np.sort(rng.uniform(-1000, 1000, 30))
        e = rng.normal(size=30) + 0.01 * p
        w, a, b = straightness_minimum_zone(p, e)
        assert w <= straightness_ls(p, e) + 1e-12
        r = e - a - b * p
        assert np.max(np.abs(r)) == pytest.approx(w / 2)
        # no other slope does better (brute force)
        bs = np.linspace(b - 0.01, b + 0.01, 2001)
        R = e[None] - bs[:, None] * p[None]
        assert np.min(R.max(1) - R.min(1)) >= w - 1e-12


def test_table1_stats():
    r = np.array([1.0, -1.0, 3.0, 1.0])
    s = table1_stats(r)
    assert s == {"fluctuation_um": 4.0, "mean_um": 1.0, "mean_square_deviation_um2": 2.0}


def test_volumetric_error_removes_rigid_motion_only():
    rng = np.random.default_rng(0)
    X = rng.uniform([0, 0, -1000], [5000, 3000, 0], (500, 3))
    c = X - X.mean(0)
    w = np.array([3.0, -2.0, 5.0])  # urad
    t = np.array([4.0, -1.0, 2.0])
    rigid = t + 1e-3 * np.cross(w, c)
    res = volumetric_error(rigid, np.zeros_like(rigid), X)
    assert res["rms_um"] < 1e-9
    assert np.allclose(res["removed"]["rotation_urad"], w) and np.allclose(res["removed"]["translation_um"], t)
    shear = np.zeros_like(X)
    shear[:, 0] = 1e-3 * 10 * c[:, 1]  # 10 urad out-of-squareness: not rigid, stays (half of it)
    res = volumetric_error(shear, 0 * shear, X)
    assert res["rms_um"] > 0.3 * 1e-2 * np.std(c[:, 1])
    assert volumetric_error(shear, 0 * shear, X, remove="straightness")["rms_um"] < 1e-9


def test_run_detrended_target_means_removes_each_runs_line():
    from fitting.evaluate import run_detrended_target_means

    p = np.tile(np.linspace(0.0, 900.0, 10), 2)
    shape = 4.0 * np.sin(p / 150.0)
    shape_ref = shape - np.polyval(np.polyfit(p[:10], shape[:10], 1), p)
    e = shape + np.where(np.arange(20) < 10, 3.0 + 0.02 * p, -1.0 - 0.01 * p)
    centres, mean, count = run_detrended_target_means(p, e, np.repeat(["a", "b"], 10))
    assert np.allclose(centres, p[:10]) and count.tolist() == [2] * 10
    assert np.allclose(mean, shape_ref[:10], atol=1e-9)


def test_lsq_on_few_targets_chooses_smoothing_without_numeric_warnings():
    """Seven targets, one forward pass: the GCV grid's best point borders smoothing parameters
    with no residual degrees of freedom (GCV = inf there). The bounded search around it used to
    emit numpy's 'invalid value' warning from Brent's parabola through the infinite end (seen in
    `truerail fit` output); the fit is the same and now silent."""
    import warnings

    x = np.array([75.4, 193.9, 326.8, 379.5, 620.9, 687.9, 759.0])
    data = make_data(lambda p: 5.0 * np.sin(p / 200.0), x, [(0.0, 0.0)], sigma=0.01, seed=0, passes=("f",))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = fit_component(data, "lsq")
    assert np.isfinite(fit.stats["lambda"]) and fit.stats["lambda"] > 0 and fit.stats["edf"] < 7
    assert fit.stats["max_residual_um"] < 0.1  # 7 points of a smooth wave, 0.01 um noise


def _wave_at_targets(seed, scatter_mm=0.005, runs=4, cycles=5, noise_um=0.2, n_targets=14):
    """Readings of a 16 um wave of 4.3 cycles over 14 targets of a 237 mm axis (the random
    sweep's seed 25: a shape at the resolution of its targets, so that GCV's best is nearly to
    interpolate them), ``runs`` runs of ``cycles`` forward passes, each run its own set-up line,
    positions written as reached (``scatter_mm`` sd about the targets)."""
    rng = np.random.default_rng(seed)
    targets = np.linspace(314.7, 551.5, n_targets) + np.r_[0, rng.uniform(-4, 4, n_targets - 2), 0]
    wave = lambda y: 8.0 * np.sin((y - 314.7) / 236.8 * 2 * np.pi * 4.3)  # noqa: E731
    P, E, R = [], [], []
    for run in range(runs):
        for _ in range(cycles):
            P.append(targets + rng.normal(0.0, scatter_mm, targets.size))
            E.append(wave(targets) + 10.0 * run + 0.01 * run * P[-1] + rng.normal(0.0, noise_um, targets.size))
            R.append(np.full(targets.size, run))
    p = np.concatenate(P)
    return ComponentData(p, np.concatenate(E), np.concatenate(R), np.ones(p.size, bool), name="YX"), targets, wave


def test_lsq_with_a_knot_at_every_target_has_no_part_that_vanishes_at_them():
    """With every reading at its target and a knot at each, the data determine G - 2 of the
    shape's directions and two vanish at every target: the penalised fit has no part in them.
    In floating point they kept a roundoff eigenvalue (~1e-13 of the largest) and coefficient,
    and where GCV's best smoothing is near zero (a wave at the targets' resolution) that
    roundoff divided by the smoothing swung the shape 60-250 um between its targets on 8 of
    these 20 machines (2.1 mm on the random sweep's seed 25, whose table the export refused).
    The wave's peak-to-valley is 16 um; a cubic through 14 targets of a 4.3-cycle wave
    reaches a little more between them, never 25 % more."""
    worst = 0.0
    for seed in range(20):
        data, targets, wave = _wave_at_targets(seed)
        fit = fit_component(data, "lsq")
        assert fit.stats["n_targets"] == 14
        z = np.linspace(targets[0], targets[-1], 4001)
        worst = max(worst, float(np.ptp(fit.shape(z))))
        assert float(np.ptp(fit.shape(z))) < 1.25 * float(np.ptp(wave(targets))), seed
    assert worst > 14.0  # the wave is there, not smoothed away


def test_readings_scattered_about_their_targets_are_one_target_of_each_run():
    """A tool writing the positions reached scatters one target's readings by 0.01-0.05 mm,
    above the 0.024 mm tolerance of a 237 mm axis: one run's 14 targets became 28 (the random
    sweep's seed 25), counted as targets by the fit, and by the diagnosis as the resolution its
    effect shapes and periodic search may use. Each run's steps split into its scatter and its
    spacing, so they are 14 again; runs whose targets interleave closer than 1/20 of a spacing
    are not merged (the paper machine's cutting and no-load runs), nor are two close targets of
    a one-pass run."""
    from fitting.component import Prepared, cluster_positions, target_tolerance_mm

    data, targets, _ = _wave_at_targets(3, scatter_mm=0.02, runs=1)
    assert target_tolerance_mm(data.position_mm) < 0.025  # below the scatter: the old rule split them
    prep = Prepared(data)
    assert prep.n_targets == 14 and prep.run_distinct_positions().tolist() == [14]
    assert np.abs(prep.centres_mm - targets).max() < 0.03  # the mean of 5 readings of sd 0.02 mm
    assert fit_component(data, "lsq").stats["n_targets"] == 14
    # two runs of 2 passes, on targets 50 mm apart interleaved 3 mm: 2 x 20 targets, not merged
    a = np.arange(20) * 50.0
    p = np.concatenate([a, a[::-1], a + 3.0, a[::-1] + 3.0]) + np.tile([0.0, 0.004], 40)
    run = np.repeat([0, 1], 40)
    assert cluster_positions(p, run=run)[1].size == 40
    # a one-pass run whose targets 0 and 1 mm are close beside 50 mm spacing: 21 targets
    q = np.concatenate([[0.0, 1.0], 50.0 * np.arange(1, 20)])
    assert cluster_positions(q, run=np.zeros(q.size, int))[1].size == 21
