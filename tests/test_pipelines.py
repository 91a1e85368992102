"""The Dagster definitions: they load, the ingest asset materialises with its checks in a test
instance, the landing sensor routes files to machine partitions, a failing blocking check stops
the fit, and the nightly schedule asks for one refit per machine."""

from __future__ import annotations

import datetime
import math
import shutil

import dagster as dg
import pyarrow as pa
import pytest

from pipelines.definitions import ASSETS, CHECKS, defs
from pipelines.ingest import sensors
from pipelines.modeling.schedules import nightly_refit
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource
from warehouse import Warehouse

NIGHT = datetime.datetime(2026, 12, 14, 2, 0, tzinfo=datetime.timezone.utc)


def _landing_home(tmp_path, small_fleet):
    manifest, landing = small_fleet
    home = tmp_path / "home"
    wh = Warehouse(home)
    shutil.copytree(landing, wh.layout.landing_dir, dirs_exist_ok=True)
    return manifest, home, wh


def test_definitions_load():
    dg.Definitions.validate_loadable(defs)
    keys = {a.key.to_user_string() for a in ASSETS}
    assert keys == {"measurements", "unattributed_files", "error_model", "machine_diagnosis", "recalibration_schedule"}
    repo = defs.get_repository_def()
    assert repo.has_sensor_def("landing_sensor")
    assert repo.has_schedule_def("nightly_refit")


def test_sensor_routes_new_files_once(tmp_path, small_fleet):
    manifest, home, wh = _landing_home(tmp_path, small_fleet)
    requests, new_keys, cursor = sensors.landing_requests(
        wh.layout.landing_dir, None, set(), sensors.INGEST_SELECTION
    )
    assert new_keys == sorted(manifest.machine_ids)
    assert sorted(r.partition_key for r in requests) == sorted(manifest.machine_ids)
    for r in requests:
        files = r.run_config["ops"]["measurements"]["config"]["files"]
        assert files and all(r.partition_key in p for p in files)
    # Nothing new: nothing requested.
    again, keys2, cursor2 = sensors.landing_requests(wh.layout.landing_dir, cursor, set(new_keys), sensors.INGEST_SELECTION)
    assert again == [] and keys2 == [] and cursor2 == cursor


def _materialize(home, instance, machine_id, selection):
    return dg.materialize(
        [*ASSETS, *CHECKS],
        selection=selection,
        partition_key=machine_id,
        instance=instance,
        resources={"warehouse": WarehouseResource(home=str(home))},
        raise_on_error=False,
    )


def test_ingest_asset_materialises_with_checks(tmp_path, small_fleet):
    manifest, home, wh = _landing_home(tmp_path, small_fleet)
    machine_id = sorted(manifest.machine_ids)[0]
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions(machines.name, [machine_id])
    result = _materialize(home, instance, machine_id, [dg.AssetKey("measurements")])
    assert result.success
    (mat,) = result.asset_materializations_for_node("measurements")
    assert mat.metadata["n_points"].value == manifest.points_per_machine[machine_id]
    assert mat.metadata["n_runs"].value == manifest.runs_per_machine[machine_id]
    checks = {e.check_name: e for e in result.get_asset_check_evaluations()}
    assert checks["conforms_to_v1"].passed
    assert checks["conforms_to_v1"].metadata["n_rows"].value == manifest.points_per_machine[machine_id]
    assert checks["runs_are_bidirectional"].passed


def test_failing_blocking_check_stops_the_fit(tmp_path, small_fleet, monkeypatch):
    manifest, home, wh = _landing_home(tmp_path, small_fleet)
    machine_id = sorted(manifest.machine_ids)[0]
    real_points = Warehouse.points

    def corrupted_points(self, m):
        # What a faulty upstream tool could leave behind: one error written in mm * 1e6 (nm?).
        table = real_points(self, m)
        errors = table.column("error_um").to_numpy().copy()
        errors[3] = 7.5e4
        return table.set_column(table.schema.get_field_index("error_um"), "error_um", pa.array(errors))

    monkeypatch.setattr(Warehouse, "points", corrupted_points)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions(machines.name, [machine_id])
    result = _materialize(home, instance, machine_id, [dg.AssetKey("measurements"), dg.AssetKey("error_model")])
    assert not result.success
    checks = {e.check_name: e for e in result.get_asset_check_evaluations()}
    assert not checks["conforms_to_v1"].passed
    assert any("error_um" in f for f in checks["conforms_to_v1"].metadata["failures"].value)
    assert result.asset_materializations_for_node("error_model") == []
    assert wh.sql("SELECT count(*) FROM model_versions")[1][0][0] == 0


def test_diagnosis_asset_metadata_are_the_reports_numbers(tmp_path, small_fleet):
    """Ingest, fit and diagnose one machine partition: the diagnosis materialisation carries the
    report's figures as numeric metadata (what the UI plots), equal to the report it also holds."""
    manifest, home, wh = _landing_home(tmp_path, small_fleet)
    machine_id = sorted(manifest.machine_ids)[0]
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions(machines.name, [machine_id])
    result = _materialize(home, instance, machine_id, sensors.INGEST_SELECTION)
    assert result.success
    (mat,) = result.asset_materializations_for_node("machine_diagnosis")
    meta = mat.metadata
    report = meta["report"].value
    assert report["machine_id"] == machine_id and report["model_version"] == meta["model_version"].value == 1
    assert meta["n_effects"].value == len(report["effects"])
    for key in ("rms", "max"):
        for when in ("before", "after"):
            assert isinstance(meta[f"error_{when}_{key}_um"], dg.FloatMetadataValue)
            assert meta[f"error_{when}_{key}_um"].value == pytest.approx(report[f"error_{when}_um"][key])
    assert 0.0 < report["error_after_um"]["rms"] <= report["error_before_um"]["rms"]
    assert meta["noise_um"].value == pytest.approx(report["noise_um"]) and 0.1 < meta["noise_um"].value < 2.0
    assert meta["n_unexplained"].value == len(report["unexplained"])
    # the simulator's noise is white: no kind of run shows noise correlated in time
    assert meta["n_kinds_noise_correlated_in_time"].value == 0
    assert math.isnan(meta["noise_lag1_autocorrelation_max"].value)
    # the simulator writes no reading errors: the screen tested every point of its bidirectional runs
    assert meta["n_outliers"].value == len(report["outliers"]["points"]) == 0
    assert report["outliers"]["n_points_tested"] == report["method"]["n_points"]
    # one noise for every instrument of the simulator: no group weighted, every group estimated
    assert meta["n_noise_groups_weighted"].value == 0 and meta["largest_noise_ratio"].value == 1.0
    assert len(report["noise_by_instrument"]) >= 7  # six components and the diagonals at least
    assert all(g["repeatability_um"] == pytest.approx(report["noise_um"], rel=0.5) for g in report["noise_by_instrument"])
    # a full simulated campaign: every effect can be tested
    assert meta["n_effects_not_testable"].value == 0 and meta["not_testable"].value == "none"


def test_nightly_schedule_requests_one_refit_per_machine():
    # The contexts are closed before the instance: a schedule context opens its own instance from
    # the ref on first use and, left to the garbage collector, would close it after the test's,
    # restoring the process-wide defs-state storage to the disposed one (dagster then fails
    # "undefined DagsterInstance weakref" in a later test that loads definitions in-process).
    with dg.instance_for_test() as instance:
        with dg.build_schedule_context(instance=instance, scheduled_execution_time=NIGHT) as context:
            assert isinstance(nightly_refit(context), dg.SkipReason)
        instance.add_dynamic_partitions(machines.name, ["M02", "M01"])
        with dg.build_schedule_context(instance=instance, scheduled_execution_time=NIGHT) as context:
            requests = nightly_refit(context)
        assert [r.partition_key for r in requests] == ["M01", "M02"]
        assert [r.run_key for r in requests] == ["M01:2026-12-14", "M02:2026-12-14"]


def test_dg_loads_the_code_location():
    """`dg dev` / `dg check defs` (dagster-dg-cli) load the project from pyproject's [tool.dg]."""
    import subprocess
    import sys
    from pathlib import Path

    dg_cli = Path(sys.executable).with_name("dg")
    root = Path(__file__).resolve().parent.parent
    done = subprocess.run([str(dg_cli), "check", "defs"], cwd=root, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "All definitions loaded successfully." in done.stdout + done.stderr


def test_diagnosis_asset_plots_noise_correlated_in_time(tmp_path):
    """Another tool's campaign whose readings carry AR(1) noise along each run (lag-1 0.6): the
    diagnosis materialisation counts the kinds of run whose residual the two passes name as
    noise correlated in time, and the largest lag-1 correlation, for the UI to plot over the
    campaigns (air turbulence in a hall is a thing to watch, not a machine error)."""
    import numpy as np
    from foreign_tool import ForeignMachine, concat, full_plan, with_time_correlated_noise, write_csv

    rng = np.random.default_rng([0, 60])
    tr = {a: (0.0, float(rng.uniform(800.0, 3000.0))) for a in "XYZ"}
    shapes = {c: (lambda p, a=float(rng.uniform(3, 10)), L=tr[c[0]][1]: a * np.sin(2 * np.pi * 1.5 * p / L))
              for c in ("XY", "XZ", "YX", "YZ", "ZX", "ZY")}
    m = ForeignMachine("AR-HALL", tr, shapes, noise_um=0.05)
    table = concat(full_plan(m, rng, {a: 25 for a in "XYZ"}, NIGHT))
    home = tmp_path / "home"
    wh = Warehouse(home)
    wh.layout.landing_dir.mkdir(parents=True, exist_ok=True)
    write_csv(with_time_correlated_noise(table, rng, 0.4, 0.6), wh.layout.landing_dir / "AR-HALL.csv")
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions(machines.name, ["AR-HALL"])
    result = _materialize(home, instance, "AR-HALL", sensors.INGEST_SELECTION)
    assert result.success
    (mat,) = result.asset_materializations_for_node("machine_diagnosis")
    meta = mat.metadata
    in_time = [u for u in meta["report"].value["unexplained"]
               if u["test"] == "signs" and (u["passes"] or {}).get("pattern") == "in_time"]
    assert meta["n_kinds_noise_correlated_in_time"].value == len(in_time) >= 5  # 7 kinds of run
    assert 0.45 <= meta["noise_lag1_autocorrelation_max"].value <= 0.9
