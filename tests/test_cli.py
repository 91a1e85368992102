"""The ``truerail`` command (contracts §3): exit codes, one-line refusals, output formats."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cli.main import main


def run(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture()
def ingested(tmp_path, small_fleet, capsys):
    manifest, landing = small_fleet
    home = str(tmp_path / "home")
    code, out, err = run(capsys, "--home", home, "ingest", str(landing))
    assert code == 0, err
    return manifest, home


def test_ingest_then_sql_counts(ingested, capsys):
    manifest, home = ingested
    code, out, err = run(capsys, "sql", "--home", home, "--csv", "SELECT count(*) AS n FROM points")
    assert code == 0
    assert out.splitlines() == ["n", str(manifest.n_points)]
    code, out, _ = run(capsys, "--home", home, "sql", "--json", "SELECT machine_id, count(*) AS n_runs FROM runs GROUP BY 1 ORDER BY 1")
    assert json.loads(out) == [{"machine_id": m, "n_runs": manifest.runs_per_machine[m]} for m in sorted(manifest.machine_ids)]


def test_reingest_is_a_noop(ingested, small_fleet, capsys):
    manifest, home = ingested
    _, landing = small_fleet
    code, out, _ = run(capsys, "--home", home, "ingest", str(landing))
    assert code == 0
    assert out.count("unchanged") == len(manifest.files) and "landed" not in out
    _, out, _ = run(capsys, "--home", home, "sql", "--csv", "SELECT count(*) FROM points")
    assert out.splitlines()[1] == str(manifest.n_points)


def test_refused_file_exit_code_and_one_line_reason(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "machine_id,run_id,measured_at,test,axis,direction,x_mm,y_mm,z_mm,error_um,travel\n"
        + "".join(
            f"M9,R1,2026-01-01T00:00:{i:02d}+00:00,straightness,X,Y,{100 * i},0,0,{'abc' if i == 3 else 1.5},forward\n"
            for i in range(6)
        )
    )
    home = str(tmp_path / "home")
    code, out, err = run(capsys, "--home", home, "ingest", str(bad))
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("truerail: refused")
    assert "bad.csv" in lines[0] and "row 4" in lines[0] and "error_um" in lines[0] and "'abc'" in lines[0]
    _, out, _ = run(capsys, "--home", home, "sql", "--csv", "SELECT count(*) FROM points")
    assert out.splitlines()[1] == "0"


def test_sql_is_read_only(ingested, capsys):
    _, home = ingested
    code, out, err = run(capsys, "--home", home, "sql", "DELETE FROM run_catalog")
    assert code == 2 and err.startswith("truerail: ") and len(err.strip().splitlines()) == 1


def test_fit_and_predict_round_trip(ingested, tmp_path, capsys):
    manifest, home = ingested
    machine_id = sorted(manifest.machine_ids)[0]
    code, out, err = run(capsys, "--home", home, "fit", "--machine", machine_id)
    assert code == 0, err
    assert machine_id in out
    points = tmp_path / "targets.csv"
    points.write_text("x_mm,y_mm,z_mm,label\n100,200,50,a\n900,50,10,b\n")
    out_csv = tmp_path / "pred.csv"
    code, _, err = run(capsys, "--home", home, "predict", "--machine", machine_id, "--points", str(points), "--out", str(out_csv))
    assert code == 0, err
    rows = list(csv.DictReader(out_csv.open()))
    assert [r["label"] for r in rows] == ["a", "b"]
    assert all(np.isfinite(float(r[c])) for r in rows for c in ("dx_um", "dy_um", "dz_um"))
    # The same numbers as the registered model, evaluated directly.
    from service.predict import load_spatial_model
    from warehouse import Warehouse

    model, _ = load_spatial_model(Warehouse(home), machine_id)
    dx, dy, dz = model.predict(np.array([100.0, 900.0]), np.array([200.0, 50.0]), np.array([50.0, 10.0]))
    assert np.allclose([float(r["dz_um"]) for r in rows], dz, atol=1e-3)


def test_predict_bad_points_file_names_row_and_column(ingested, tmp_path, capsys):
    manifest, home = ingested
    machine_id = sorted(manifest.machine_ids)[0]
    assert run(capsys, "--home", home, "fit", "--machine", machine_id)[0] == 0
    points = tmp_path / "targets.csv"
    points.write_text("x_mm,y_mm,z_mm,condition\n1,2,3,no_load\n1,2,3,milling\n")
    code, _, err = run(capsys, "--home", home, "predict", "--machine", machine_id, "--points", str(points))
    assert code == 2
    assert "targets.csv" in err and "row 2" in err and "condition" in err and "milling" in err


def test_unknown_machine_is_refused(ingested, capsys):
    _, home = ingested
    code, _, err = run(capsys, "--home", home, "fit", "--machine", "NOPE")
    assert code == 2 and "NOPE" in err


def test_export_tables_reproduce_the_model(ingested, tmp_path, capsys):
    manifest, home = ingested
    machine_id = sorted(manifest.machine_ids)[0]
    assert run(capsys, "--home", home, "fit", "--machine", machine_id)[0] == 0
    out = tmp_path / "export"
    for fmt in ("csv", "json", "sinumerik-cec"):
        code, stdout, err = run(capsys, "--home", home, "export", "--machine", machine_id, "--format", fmt, "--out", str(out))
        assert code == 0, err
    folder = out / f"{machine_id}_v0001_json"
    doc = json.loads(next(folder.glob("*_v0001.json")).read_text())
    info = json.loads((folder / "export.json").read_text())
    # A straightness-only model is separable: the tables carry it up to the linear interpolation
    # between points, whose pitch keeps that within 0.1 um per table (a tenth of the noise); two
    # tables add up on each output axis.
    assert info["unrepresented_max_um"] <= 2 * 0.1 + 1e-9
    assert {(t["input_axis"], t["output_axis"]) for t in doc["tables"]} == {
        ("X", "Y"), ("X", "Z"), ("Y", "X"), ("Y", "Z"), ("Z", "X"), ("Z", "Y")}
    assert all(len(t["correction_um"]) <= 1025 for t in doc["tables"])
    assert info["interpolation_max_um"] <= 0.1
    cec = next((out / f"{machine_id}_v0001_sinumerik-cec").glob("*.INI")).read_text()
    assert cec.startswith(";") and "$AN_CEC_INPUT_AXIS[0]=AX1" in cec and cec.rstrip().endswith("M17")
    csvs = sorted((out / f"{machine_id}_v0001_csv").glob("*.csv"))
    assert len(csvs) == 6


def test_export_beyond_the_safe_limit_is_refused(ingested, tmp_path, capsys):
    manifest, home = ingested
    machine_id = sorted(manifest.machine_ids)[0]
    assert run(capsys, "--home", home, "fit", "--machine", machine_id)[0] == 0
    out = tmp_path / "export"
    code, _, err = run(capsys, "--home", home, "export", "--machine", machine_id, "--format", "csv",
                       "--out", str(out), "--max-correction-um", "1")
    assert code == 2 and "exceeds the safe limit of 1 um" in err
    assert not out.exists() or not any(out.iterdir())


def test_one_pass_runs_fit_and_warnings_are_summarised(tmp_path, capsys):
    """Runs measured in one direction only (a common shortcut) still give a model: their line
    is estimable; the replicate noise of such a component is undefined and stored as null."""
    import pyarrow.compute as pc

    from simulator import random_machine, simulate_machine, write_v1

    table, _ = simulate_machine(random_machine("F1", np.random.default_rng(3)), seed=2)
    path = write_v1(table.filter(pc.equal(table["travel"], "forward")), tmp_path / "forward.csv")
    home = str(tmp_path / "home")
    code, out, err = run(capsys, "--home", home, "ingest", str(path))
    assert code == 0
    n_runs = len(set(table["run_id"].to_pylist()))
    assert err == ""  # stderr is kept for the one-line reason of a refusal
    assert out.count("warning:") == 5 and f"and {n_runs - 5} more warnings" in out
    code, out, err = run(capsys, "--home", home, "fit", "--machine", "F1")
    assert code == 0, err
    _, out, _ = run(capsys, "--home", home, "sql", "--csv", "SELECT n_warnings FROM ingest_log")
    assert out.splitlines()[1] == str(n_runs)


def test_fit_of_the_fleet_is_all_or_nothing(ingested, capsys):
    manifest, home = ingested
    code, _, err = run(capsys, "--home", home, "fit", "--method", "no-such-method")
    assert code == 2 and "nothing registered" in err and len(err.strip().splitlines()) == 1
    _, out, _ = run(capsys, "--home", home, "sql", "--csv", "SELECT count(*) FROM model_versions")
    assert out.splitlines()[1] == "0"
    assert run(capsys, "--home", home, "fit")[0] == 0
    _, out, _ = run(capsys, "--home", home, "sql", "--csv", "SELECT count(*) FROM model_versions")
    assert out.splitlines()[1] == str(len(manifest.machine_ids))
