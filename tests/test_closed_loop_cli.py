"""The closed loop through the command line: ingest -> fit -> diagnose --json / --apply /
--report -> predict with the extended model. One simulated machine with a squareness error
nobody declared (the file carries no hint of it)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cli.main import main
from simulator import Squareness, random_machine, simulate_machine, write_v1

#: The squareness the simulator puts into the machine, µrad (issue 4: "from 20 urad").
ALPHA_URAD = 30.0


@pytest.fixture(scope="module")
def machine_home(tmp_path_factory):
    root = tmp_path_factory.mktemp("closed-loop")
    spec = random_machine("SQ1", np.random.default_rng(11), effects=(Squareness("XY", ALPHA_URAD),))
    table, truth = simulate_machine(spec, seed=5)
    path = write_v1(table, root / "SQ1.csv")
    home = str(root / "home")
    assert main(["--home", home, "ingest", str(path)]) == 0
    assert main(["--home", home, "fit", "--machine", "SQ1"]) == 0
    return home, truth


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_diagnose_json_names_the_undeclared_squareness(machine_home, capsys):
    home, truth = machine_home
    code, out, err = _run(capsys, "--home", home, "diagnose", "--machine", "SQ1", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["machine_id"] == "SQ1" and report["model_version"] == 1
    squareness = [e for e in report["effects"] if e["effect"] == "squareness"]
    assert [e["plane"] for e in squareness] == ["XY"]
    assert squareness[0]["parameters"]["urad"] == pytest.approx(ALPHA_URAD, rel=0.2)
    # Held-out error: the effect removes most of the error it explains, down to about the noise.
    assert squareness[0]["error_after_um"]["rms"] < 0.5 * squareness[0]["error_before_um"]["rms"]
    assert report["error_after_um"]["rms"] < report["error_before_um"]["rms"]
    assert report["error_after_um"]["rms"] < 1.5 * truth.noise_um


def test_apply_registers_a_version_that_predict_uses(machine_home, tmp_path, capsys):
    home, truth = machine_home
    code, out, err = _run(capsys, "--home", home, "diagnose", "--machine", "SQ1", "--apply", "--report", str(tmp_path / "report"))
    assert code == 0, err
    assert "registered as model version 2 (parent 1)" in out
    for name in ("residual_before.png", "residual_after.png", "effect_1_squareness.png"):
        assert (tmp_path / "report" / name).stat().st_size > 20_000  # real plots, not empty canvases
    assert "squareness (plane XY)" in (tmp_path / "report" / "diagnosis.txt").read_text()
    _, out, _ = _run(capsys, "--home", home, "sql", "--csv",
                     "SELECT version, parent_version FROM model_versions WHERE machine_id = 'SQ1' ORDER BY version")
    assert out.splitlines()[1:] == ["1,", "2,1"]
    # Version 2 carries the shear dx = alpha * y: the difference to version 1 grows with y.
    points = tmp_path / "p.csv"
    lo, hi = truth.travel_mm["Y"]
    x0, z0 = (sum(truth.travel_mm["X"]) / 2, sum(truth.travel_mm["Z"]) / 2)
    points.write_text(f"x_mm,y_mm,z_mm\n{x0},{lo},{z0}\n{x0},{hi},{z0}\n")
    preds = {}
    for version in ("1", "2"):
        out_csv = tmp_path / f"v{version}.csv"
        assert _run(capsys, "--home", home, "predict", "--machine", "SQ1", "--points", str(points),
                    "--version", version, "--out", str(out_csv))[0] == 0
        preds[version] = [float(r["dx_um"]) for r in csv.DictReader(out_csv.open())]
    shear = (preds["2"][1] - preds["1"][1]) - (preds["2"][0] - preds["1"][0])
    assert shear == pytest.approx(ALPHA_URAD * (hi - lo) * 1e-3, rel=0.2)
    # Applying again finds the same effect in the extended model's data: nothing new registered.
    code, out, err = _run(capsys, "--home", home, "diagnose", "--machine", "SQ1", "--apply")
    assert code == 0, err
    assert "nothing new to apply: model version 2 already includes these effects" in out
    assert "already includes: squareness XY" in out
