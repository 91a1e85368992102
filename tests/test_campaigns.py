"""Campaigns: the model is fitted on the latest calibration visit (per kind of run); drift shows in SQL."""

from __future__ import annotations

import numpy as np
import pyarrow.compute as pc
import pytest

from fitting.campaigns import CAMPAIGN_GAP_DAYS, campaign_of_rows
from service.modeling import fit_and_register
from simulator import random_machine, simulate_machine, write_v1
from warehouse import Warehouse

DAY_US = 86_400 * 10**6


def test_runs_are_grouped_by_time_gaps():
    # Three runs over two days, then two runs 90 days later; a run straddling midnight stays whole.
    starts = np.array([0, 1, 2, 90, 91]) * DAY_US
    t = np.concatenate([starts, starts + DAY_US // 2])
    run = np.tile(np.arange(5), 2)
    assert campaign_of_rows(t, run).tolist() == [0, 0, 0, 1, 1] * 2
    # A gap just under the threshold keeps one campaign; just over it splits.
    gap = int((CAMPAIGN_GAP_DAYS - 0.5) * DAY_US)
    assert campaign_of_rows(np.array([0, gap]), np.array([0, 1])).tolist() == [0, 0]
    gap = int((CAMPAIGN_GAP_DAYS + 0.5) * DAY_US)
    assert campaign_of_rows(np.array([0, gap]), np.array([0, 1])).tolist() == [0, 1]


def test_refit_after_a_new_campaign_uses_it_alone_and_drift_is_queryable(tmp_path):
    spec = random_machine("D1", np.random.default_rng(5), drift_um_per_year=40.0)
    table, _ = simulate_machine(spec, campaigns=2, days_between=120, seed=1)
    first = table.filter(pc.starts_with(table["run_id"], "C1-"))
    second = table.filter(pc.starts_with(table["run_id"], "C2-"))
    wh = Warehouse(tmp_path / "home")
    wh.ingest([write_v1(first, tmp_path / "c1.csv")])
    v1 = fit_and_register(wh, "D1")
    wh.ingest([write_v1(second, tmp_path / "c2.csv")])
    v2 = fit_and_register(wh, "D1")
    assert (v1.version, v2.version) == (1, 2)
    straight_c2 = len(set(second.filter(pc.equal(second["test"], "straightness"))["run_id"].to_pylist()))
    assert v2.n_runs == straight_c2
    assert v2.figures["n_campaigns"] == 2 and v2.figures["n_rows_earlier_campaigns"] == first.num_rows
    _, rows = wh.sql(
        "SELECT component, change_um, change_um_per_year FROM component_history "
        "WHERE machine_id = 'D1' AND version = 2 ORDER BY component"
    )
    assert [r[0] for r in rows] == ["XY", "XZ", "YX", "YZ", "ZX", "ZY"]
    assert all(r[1] is not None for r in rows)
    # The rate is the change over the 120 days between the campaigns, per year.
    for _, change, rate in rows:
        assert rate == pytest.approx(change * 365.25 / 120, rel=0.1)


def test_a_later_recheck_of_one_component_replaces_it_and_keeps_the_others(tmp_path):
    """After a repair only XZ is re-measured, 120 days later. The refit takes XZ from that visit
    and every other component (and the diagonals) from the campaign before: the latest visit
    alone would have left a one-component model."""
    spec = random_machine("D3", np.random.default_rng(6), drift_um_per_year=40.0)
    table, _ = simulate_machine(spec, campaigns=2, days_between=120, seed=2)
    first = table.filter(pc.starts_with(table["run_id"], "C1-"))
    second = table.filter(pc.starts_with(table["run_id"], "C2-"))
    xz = pc.and_(pc.equal(second["test"], "straightness"),
                 pc.and_(pc.equal(second["axis"], "X"), pc.equal(second["direction"], "Z")))
    recheck = second.filter(xz)
    wh = Warehouse(tmp_path / "home")
    wh.ingest([write_v1(first, tmp_path / "c1.csv"), write_v1(recheck, tmp_path / "c2-xz.csv")])
    fit = fit_and_register(wh, "D3")
    runs = lambda t: set(t.filter(pc.equal(t["test"], "straightness"))["run_id"].to_pylist())  # noqa: E731
    first_not_xz = first.filter(pc.invert(pc.and_(pc.equal(first["axis"], "X"), pc.equal(first["direction"], "Z"))))
    assert fit.n_runs == len(runs(recheck)) + len(runs(first_not_xz))
    assert fit.figures["n_campaigns"] == 2 and fit.figures["n_kinds_from_earlier_campaigns"] == 5 + len(
        set(zip(*(first.filter(pc.equal(first["test"], "diagonal"))[c].to_pylist() for c in ("axis", "direction")))))
    # the rows left out are exactly the first campaign's XZ runs
    assert fit.figures["n_rows_earlier_campaigns"] == first.num_rows - first_not_xz.num_rows
    model = wh.load_model("D3")
    assert set(model["model"]["components"]) == {"XY", "XZ", "YX", "YZ", "ZX", "ZY"}
    assert set(model["run_ids"]) >= runs(recheck) and not set(model["run_ids"]) & (runs(first) - runs(first_not_xz))
    # each component keeps the date of its own measurement: the re-check of XZ does not make the
    # machine's other components look recent in the recalibration schedule
    from warehouse.db import RECALIBRATION_MAX_INTERVAL_DAYS

    _, rows = wh.sql("SELECT component, measured_until FROM component_history WHERE machine_id = 'D3'")
    when = dict(rows)
    assert (when["XZ"] - max(v for c, v in when.items() if c != "XZ")).days >= 100
    _, ((last, due, due_component),) = wh.sql(
        "SELECT last_campaign_at, due_at, due_component FROM recalibration WHERE machine_id = 'D3'")
    assert last == when["XZ"]
    oldest = min(when.values())
    assert (due - oldest).days <= RECALIBRATION_MAX_INTERVAL_DAYS and due_component != "XZ"


def test_recalibration_view_schedules_by_drift(tmp_path):
    """A machine drifting fast is due before the yearly interval; the due date follows from the
    tolerance and its rate (view ``recalibration``)."""
    from warehouse.db import RECALIBRATION_MAX_INTERVAL_DAYS, RECALIBRATION_TOLERANCE_UM

    spec = random_machine("D2", np.random.default_rng(8), drift_um_per_year=60.0)
    table, _ = simulate_machine(spec, campaigns=2, days_between=120, seed=4)
    wh = Warehouse(tmp_path / "home")
    for k in ("C1-", "C2-"):
        wh.ingest([write_v1(table.filter(pc.starts_with(table["run_id"], k)), tmp_path / f"{k}.csv")])
        fit_and_register(wh, "D2")
    _, rows = wh.sql("SELECT fastest_component, drift_um_per_year, date_diff('day', last_campaign_at, due_at) FROM recalibration")
    ((component, rate, days),) = rows
    assert component in {"XY", "XZ", "YX", "YZ", "ZX", "ZY"} and rate > 0
    assert days == min(RECALIBRATION_MAX_INTERVAL_DAYS, int(RECALIBRATION_TOLERANCE_UM / rate * 365.25))
    assert days < RECALIBRATION_MAX_INTERVAL_DAYS


def test_fleet_recalibration_asset_reports_the_schedule(tmp_path):
    """The Dagster asset over the view: one machine drifting fast (due within months) and one
    measured once (due a year after its campaign); numeric metadata for the UI."""
    import datetime as dt

    import dagster as dg

    from pipelines.fleet.assets import recalibration_schedule
    from pipelines.resources import WarehouseResource
    from service.fleet import recalibration_schedule as schedule
    from warehouse.db import RECALIBRATION_MAX_INTERVAL_DAYS

    wh = Warehouse(tmp_path / "home")
    fast = random_machine("F1", np.random.default_rng(8), drift_um_per_year=60.0)
    table, _ = simulate_machine(fast, campaigns=2, days_between=120, seed=4)
    for k in ("C1-", "C2-"):
        wh.ingest([write_v1(table.filter(pc.starts_with(table["run_id"], k)), tmp_path / f"f{k}.csv")])
        fit_and_register(wh, "F1")
    once, _ = simulate_machine(random_machine("S1", np.random.default_rng(9)), seed=5)
    wh.ingest([write_v1(once, tmp_path / "s.csv")])
    fit_and_register(wh, "S1")

    _, rows = wh.sql("SELECT machine_id, date_diff('day', last_campaign_at, due_at) FROM recalibration ORDER BY 1")
    days = dict(rows)
    assert days["S1"] == RECALIBRATION_MAX_INTERVAL_DAYS and days["F1"] < RECALIBRATION_MAX_INTERVAL_DAYS
    s = schedule(wh)
    assert sorted(r["machine_id"] for r in s.rows) == ["F1", "S1"]
    assert [r["due_at"] for r in s.rows] == sorted(r["due_at"] for r in s.rows)  # soonest first

    result = dg.materialize([recalibration_schedule], resources={"warehouse": WarehouseResource(home=str(wh.home))})
    assert result.success
    meta = result.asset_materializations_for_node("recalibration_schedule")[0].metadata
    assert meta["n_machines"].value == 2
    f1 = next(r for r in s.rows if r["machine_id"] == "F1")
    assert meta["max_drift_um_per_year"].value == pytest.approx(f1["drift_um_per_year"]) and f1["drift_um_per_year"] > 0
    today = dt.datetime.now(dt.timezone.utc).date()
    assert meta["days_to_next_due"].value == min((r["due_at"].date() - today).days for r in s.rows)
    assert "| F1 |" in meta["schedule"].value and "| S1 |" in meta["schedule"].value
    # the component that falls due: F1's fastest-drifting one; S1's are all on the yearly interval
    assert f1["due_component"] == f1["fastest_component"]
    assert next(r for r in s.rows if r["machine_id"] == "S1")["due_component"] in {"XY", "XZ", "YX", "YZ", "ZX", "ZY"}
    assert f"| {f1['due_component']} | {f1['fastest_component']} |" in meta["schedule"].value
