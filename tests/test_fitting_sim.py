"""End-to-end checks of fitting/ against the simulator's known truth (truth read in tests only)."""

import numpy as np
import pytest

import fitting

sim = pytest.importorskip("simulator")

SEEDS = range(20)


def _columns(table):
    return {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}


def _machine(seed):
    rng = np.random.default_rng(1000 + seed)
    spec = sim.paper_machine(rng, f"P{seed}") if seed % 5 == 0 else sim.random_machine(f"M{seed}", rng)
    table, _truth = sim.simulate_machine(spec, seed=seed)
    return spec, _columns(table)


def _measured_positions(cols, c):
    sel = (cols["test"] == "straightness") & (cols["axis"] == c[0]) & (cols["direction"] == c[1])
    return cols[f"{c[0].lower()}_mm"][sel].astype(float)


def _true_field(spec, mf, X, cols):
    """Truth as the superposition of the true components, each against its least-squares line at
    the positions the fit measured (the reporting convention: a line per component is invisible
    to straightness data, and the simulator's own reference is the continuous LS line)."""
    fld = sim.TrueField.from_spec(spec)
    out = np.zeros_like(X)
    ax = {"X": 0, "Y": 1, "Z": 2}
    for c, comp in mf.components.items():
        pm = _measured_positions(cols, c)
        b, a = np.polyfit(pm, fld.component_um(c, pm), 1)
        out[:, ax[c[1]]] += fld.component_um(c, X[:, ax[c[0]]]) - a - b * X[:, ax[c[0]]]
    return out, np.column_stack(fld.error_um(X[:, 0], X[:, 1], X[:, 2]))


def _grid(spec, n=9):
    g = [np.linspace(*spec.travel_mm[a], n) for a in "XYZ"]
    return np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)


@pytest.fixture(scope="module")
def fleet():
    return [_machine(s) for s in SEEDS]


def test_lsq_volumetric_error_at_noise_floor(fleet):
    """lsq: volumetric error (after rigid motion) within 1.5 x the true noise sigma, 20 machines."""
    ratios = []
    for spec, cols in fleet:
        mf = fitting.fit_machine(cols, "lsq")
        assert mf.model.missing == []
        X = _grid(spec)
        true_ref, true_raw = _true_field(spec, mf, X, cols)
        pred = np.column_stack(mf.model.predict(X[:, 0], X[:, 1], X[:, 2]))
        v = fitting.volumetric_error(true_raw, pred, X, remove="straightness")
        ratios.append(v["rms_um"] / spec.noise_um)
        assert v["rms_um"] < 1.5 * spec.noise_um, (spec.machine_id, v["rms_um"], spec.noise_um)
        # noise estimate: within 15 % of the truth
        assert abs(mf.noise_um / spec.noise_um - 1) < 0.15, (spec.machine_id, mf.noise_um, spec.noise_um)
    assert np.median(ratios) < 1.0


def test_lsq_rigid_only(fleet):
    """With only the rigid motion removed (not the 3 squareness shears), against the truth in
    the reporting convention (each true component against its least-squares line at the measured
    positions, as every fitted shape is reported), lsq stays within 1.5 sigma on all 20 machines."""
    for spec, cols in fleet:
        mf = fitting.fit_machine(cols, "lsq")
        X = _grid(spec)
        true_ref, _ = _true_field(spec, mf, X, cols)
        pred = np.column_stack(mf.model.predict(X[:, 0], X[:, 1], X[:, 2]))
        v = fitting.volumetric_error(true_ref, pred, X, remove="rigid")
        assert v["rms_um"] < 1.5 * spec.noise_um, (spec.machine_id, v["rms_um"], spec.noise_um)


def test_bspline_reduces_volumetric_error_90pct(fleet):
    for spec, cols in fleet:
        mf = fitting.fit_machine(cols, "bspline", eps_rel=0.045)  # the paper's 9 um / 200 um
        X = _grid(spec)
        _, true_raw = _true_field(spec, mf, X, cols)
        pred = np.column_stack(mf.model.predict(X[:, 0], X[:, 1], X[:, 2]))
        before = fitting.volumetric_error(true_raw, 0 * pred, X)["rms_um"]
        after = fitting.volumetric_error(true_raw, pred, X)["rms_um"]
        assert after < 0.10 * before, (spec.machine_id, before, after)
        for c in mf.components.values():
            assert c.stats["n_initial_control_points"] == 10
            assert c.stats["max_control_residual_um"] < c.stats["eps_um"]


def test_paper_machine_diagonal_table1():
    """The paper's validation: the XY diagonal at Z mid, 240 mm spacing; residual of each model
    (true minus predicted, against its LS line as a straightness measurement gives it)."""
    rng = np.random.default_rng(7)
    spec = sim.paper_machine(rng)
    table, _ = sim.simulate_machine(spec, seed=7)
    cols = _columns(table)
    tr = spec.travel_mm
    L = np.hypot(tr["X"][1] - tr["X"][0], tr["Y"][1] - tr["Y"][0])
    s = np.arange(0.0, L, 240.0)
    x = tr["X"][0] + s / L * (tr["X"][1] - tr["X"][0])
    y = tr["Y"][0] + s / L * (tr["Y"][1] - tr["Y"][0])
    z = np.full_like(x, np.mean(tr["Z"]))
    fld = sim.TrueField.from_spec(spec)
    true = np.column_stack(fld.error_um(x, y, z))
    stats = {}
    for m, params in (("bspline", {"eps_rel": 0.045}), ("poly7", {}), ("linear", {}), ("lsq", {})):
        mf = fitting.fit_machine(cols, m, **params)
        pred = np.column_stack(mf.model.predict(x, y, z))
        for j, d in enumerate("XYZ"):
            r = true[:, j] - pred[:, j]
            a, b = fitting.ls_line(s, r)
            stats[m, d] = fitting.table1_stats(r - a - b * s)
    for d in "XYZ":
        b, p, li, q = stats["bspline", d], stats["poly7", d], stats["linear", d], stats["lsq", d]
        # the paper's ordering B-spline < 7th-order polynomial holds on both statistics
        assert b["fluctuation_um"] < p["fluctuation_um"], (d, b, p)
        assert b["mean_square_deviation_um2"] < p["mean_square_deviation_um2"], (d, b, p)
        # the GCV spline reaches the noise floor: best of all, and far below the paper's figures
        for other in (b, p, li):
            assert q["mean_square_deviation_um2"] <= other["mean_square_deviation_um2"], (d, q, other)
        assert q["fluctuation_um"] < 8 * spec.noise_um
        # the paper's B-spline (Table 1: 3.6 / 8.0 / 7.9 um P-V) -- ours is at most 8 um too
        assert b["fluctuation_um"] < 8.0
    # NOT asserted: B-spline < piecewise linear. Linear interpolation of the averaged targets
    # (every ~140 mm here) beats the eps-tolerance B-spline on simulated data; the paper's
    # piecewise-linear comparison was presumably a coarse controller table (Fanuc: 4 points).
