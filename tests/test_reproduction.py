"""Reproduction of the seed paper (reproduction/): claims, smoothness figures, outputs.

One reproduction run (seed 1, the paper's protocol, ~5-10 s) is shared by the tests. The
thresholds are those that hold across seeds 1-5 of the simulated paper machine (measured while
writing this file: bspline diagonal reduction X 0.79-0.82, Y 0.86-0.93, Z 0.92-0.97), not the
lucky values of one seed; see the docstring of test_bspline_diagonal_reduction for why the
paper's ">90 % in every direction" cannot hold in X here.
"""

import json

import numpy as np
import pytest

from fitting import PiecewisePoly
from reproduction import PAPER_TABLE1, PAPER_VALIDATION, ReproductionSetting, format_report, run, write_outputs
from reproduction.paper import EPS_UM, breakpoint_jumps, servo_lag_um


@pytest.fixture(scope="module")
def rep():
    return run(ReproductionSetting(seed=1))


@pytest.fixture(scope="module")
def outputs(rep, tmp_path_factory):
    return write_outputs(rep, tmp_path_factory.mktemp("repro"))


def _val(rep, d, m):
    return rep.figures["validation"][d]["methods"][m]


def test_bspline_diagonal_reduction(rep):
    """Paper: > 90 % less diagonal error after B-spline compensation. Holds in Z (the large
    error). Y reaches 86-93 % depending on the seed. X cannot: the X-direction diagonal sees
    only δx(y) (25 um P-V in the paper's own component table; the paper's 41 um diagonal must
    contain errors outside the model) while the diagonal's own noise floor is ~4.5 sigma
    (~3 um at sigma 0.67 um over 56 points), capping X at ~85 % even for a perfect model."""
    v = rep.figures["validation"]
    red = {d: v[d]["methods"]["bspline"]["reduction"] for d in "XYZ"}
    assert red["Z"] >= 0.90
    assert red["Y"] >= 0.85
    assert red["X"] >= 0.75
    assert 20.0 < v["X"]["before_um"] < 30.0  # δx(y) alone: the paper machine's 25 um component
    assert v["Z"]["before_um"] > 150.0


def test_lsq_reduces_further_than_bspline(rep):
    for d in "XYZ":
        assert _val(rep, d, "lsq")["after_um"] < _val(rep, d, "bspline")["after_um"], d
        assert _val(rep, d, "lsq")["reduction"] >= 0.84, d


def test_bspline_beats_poly7_in_table1(rep):
    for d in "XYZ":
        b, p = _val(rep, d, "bspline")["table1"], _val(rep, d, "poly7")["table1"]
        assert b["fluctuation_um"] < p["fluctuation_um"], d
        assert b["mean_square_deviation_um2"] < p["mean_square_deviation_um2"], d
    # the polynomial cannot follow the irregular 200 um δz(x): tens of um left in Z
    assert _val(rep, "Z", "poly7")["table1"]["fluctuation_um"] > 20.0


def test_bspline_meets_its_tolerance_and_components_match_paper(rep):
    for row in rep.figures["components"]:
        c = row["component"]
        f = rep.models["bspline"].components[c]
        assert f.stats["max_control_residual_um"] < EPS_UM[c], c
        assert f.stats["eps_um"] == EPS_UM[c]
        # Y/Z components and the no-load X runs cover the full travel: the paper's P-V
        pv = row.get("uncompensated_no_load_um", row["uncompensated_um"])
        assert abs(pv - row["paper_uncompensated_um"]) <= 0.1 * row["paper_uncompensated_um"] + 2.0, c
        # lsq residual at the targets stays within a few noise sigmas (sigma <= 1 um)
        assert row["methods"]["lsq"]["max_residual_um"] < 3.0, c
    assert EPS_UM["XZ"] == 9.0


def test_smoothness_linear_jumps_splines_c2(rep):
    sm = rep.figures["smoothness"]
    assert sm["linear"]["max_slope_jump_um_per_m"] > 10.0
    assert not sm["linear"]["c1"]
    for m in ("bspline", "lsq", "poly7"):
        assert sm[m]["c2"], m
        assert sm[m]["max_slope_jump_um_per_m"] < 1e-6, m
    # the paper's shock argument, quantified: a first-order servo lags by well under 1 um
    assert 0.0 < sm["linear"]["max_servo_lag_um"] < 1.0


def test_breakpoint_jumps_and_servo_lag_on_known_values():
    # slopes 1 then 3 um/mm at x = 10 mm: jump 2 um/mm = 2000 um/m; curvature 0
    pp = PiecewisePoly.linear_interpolant([0.0, 10.0, 20.0], [0.0, 10.0, 40.0])
    j = breakpoint_jumps(pp)
    np.testing.assert_allclose(j, [[0.0, 2.0, 0.0]], atol=1e-12)
    # 0.02 um/mm at 1000 mm/min: 0.333 um/s step; / 30 per s = 0.0111 um
    assert servo_lag_um(0.02, 1000.0, 30.0) == pytest.approx(0.02 * 1000.0 / 60.0 / 30.0)


def test_report_contains_paper_numbers_and_findings(rep):
    text = format_report(rep.figures)
    for (m, d), p in PAPER_TABLE1.items():
        assert f"{p[0]:6.1f}{p[1]:6.1f}{p[2]:7.1f}" in text, (m, d)
    for d, (b, a) in PAPER_VALIDATION.items():
        assert f"{b:7.0f}" in text and f"{a:7.1f}" in text
    for c, pv in (("XZ", "200"), ("XY", " 79"), ("YZ", " 52")):
        assert any(line.startswith(c) and pv in line for line in text.splitlines()), c
    assert "DOES NOT reproduce" in text and "reproduces" in text
    # measured numbers are printed: the bspline Z P-V of Table 1
    z = _val(rep, "Z", "bspline")["table1"]
    assert f"{z['fluctuation_um']:7.1f}" in text


def test_outputs_written(outputs, rep):
    for key in ("components_png", "diagonal_png"):
        p = outputs[key]
        assert p.exists() and p.stat().st_size > 10_000, key
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(outputs["json"].read_text())
    assert d["validation"]["Z"]["methods"]["bspline"]["after_um"] == pytest.approx(_val(rep, "Z", "bspline")["after_um"])
    assert len(d["validation"]["Z"]["s_mm"]) == d["validation"]["Z"]["n_points"] == 56
