"""``truerail demo``: a simulated fleet in, everything out, a summary printed.

1. The simulator writes a small fleet's campaigns (v1 files, CSV and Parquet) into the landing
   folder, plus one file as a careless export would write it (naive timestamps), and keeps its
   truth in a separate folder that nothing but the simulator's own tests reads.
2. The Dagster definitions process the landing folder exactly as the daemon would: the landing
   sensor adds one partition per machine and requests runs; each run ingests the machine's files,
   runs the blocking Great Expectations check, then fits and registers the error model.
3. A summary of what landed, what was refused and the error before and after compensation.

Re-running the demo on the same home changes nothing (ingest and registry are idempotent).
"""

from __future__ import annotations

import csv
import shutil
import sys
from pathlib import Path
from typing import TextIO

#: The demo's fleet lives in this sub-folder of the landing folder.
DEMO_FOLDER = "demo-fleet"
#: Campaigns per machine (months apart, so the fleet shows drift).
DEMO_CAMPAIGNS = 2


def _write_careless_export(source_csv: Path, target: Path, n_rows: int = 40) -> None:
    """A copy of the first rows of a real file with the UTC offsets stripped from measured_at,
    as a spreadsheet export does: the ingest must refuse it and say where and why."""
    with source_csv.open(newline="") as src:
        rows = list(csv.DictReader(src))[:n_rows]
    for row in rows:
        stamp = row["measured_at"]
        for suffix in ("+00:00", "Z"):
            if stamp.endswith(suffix):
                stamp = stamp[: -len(suffix)]
        row["measured_at"] = stamp
        row["run_id"] = "EXPORT-" + row["run_id"]
    tmp = target.with_suffix(".tmp")
    with tmp.open("w", newline="") as dst:
        writer = csv.DictWriter(dst, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(target)


def run_demo(home: str, *, n_machines: int = 4, seed: int = 2015, out: TextIO = sys.stdout) -> dict:
    """Run the demo on ``home``; returns the summary figures (also printed to ``out``)."""
    from pipelines.run import process_landing
    from simulator import simulate_fleet
    from warehouse import Warehouse

    wh = Warehouse(home)
    landing = Path(wh.layout.landing_dir) / DEMO_FOLDER
    simulated = Path(home) / "simulator-out"
    truth_dir = Path(home) / "simulator-truth"
    print(f"Truerail demo: {n_machines} simulated machines, {DEMO_CAMPAIGNS} campaigns, home {home}", file=out)
    if not simulated.exists():
        manifest = simulate_fleet(
            simulated, truth_dir, n_machines=n_machines, seed=seed, campaigns=DEMO_CAMPAIGNS, file_format="mixed"
        )
        csvs = sorted(p for p in map(Path, manifest.files) if p.suffix == ".csv")
        if csvs:
            _write_careless_export(csvs[0], simulated / "careless-export_C2.csv")
        print(
            f"  simulated {manifest.n_points} points in {manifest.n_runs} runs -> {len(manifest.files)} files",
            file=out,
        )
    summary_runs = []
    # The campaigns arrive months apart: each lands in the watched folder, the sensor routes it,
    # every machine is ingested, checked, refitted and diagnosed; then the next one arrives.
    for campaign in range(1, DEMO_CAMPAIGNS + 1):
        landing.mkdir(parents=True, exist_ok=True)
        for path in sorted(simulated.glob(f"*_C{campaign}.*")):
            target = landing / path.name
            if not target.exists():
                shutil.copyfile(path, target)
        runs = process_landing(home)
        if not runs.results:
            print(f"  campaign {campaign}: already processed (nothing new in the landing folder)", file=out)
            continue
        print(
            f"  campaign {campaign} landed: Dagster added {len(runs.partitions_added)} machine partitions, "
            f"{len(runs.succeeded)} runs succeeded, {len(runs.failed)} failed",
            file=out,
        )
        summary_runs.append({"campaign": campaign, "succeeded": len(runs.succeeded), "failed": len(runs.failed)})

    _, machine_rows = wh.sql(
        "SELECT r.machine_id, count(*) AS n_runs, sum(r.n_points) AS n_points FROM runs r"
        " GROUP BY r.machine_id ORDER BY r.machine_id"
    )
    diagnoses = _latest_diagnoses(home, [r[0] for r in machine_rows])
    _, model_rows = wh.sql(
        "SELECT machine_id, max(version) FROM model_versions GROUP BY machine_id ORDER BY machine_id"
    )
    latest = dict(model_rows)
    print("", file=out)
    header = (f"  {'machine':<12}{'runs':>6}{'points':>9}{'model':>7}{'noise um':>10}{'diag before um':>16}"
              f"{'after um':>10}   closed loop: effects found, CV error before -> after (um RMS)")
    print(header, file=out)
    summary = {"machines": {}, "rejections": [], "runs": summary_runs}
    for machine_id, n_runs, n_points in machine_rows:
        line = f"  {machine_id:<12}{n_runs:>6}{int(n_points):>9}"
        figures = {"n_runs": int(n_runs), "n_points": int(n_points)}
        if machine_id in latest:
            record = wh.load_model(machine_id, latest[machine_id])
            stats = record.get("stats", {})
            before, after = stats.get("holdout_before_rms_um"), stats.get("holdout_after_rms_um")
            line += f"{'v' + str(latest[machine_id]):>7}{record['noise_um']:>10.2f}"
            line += f"{_num(before):>16}{_num(after):>10}"
            figures.update(version=latest[machine_id], noise_um=record["noise_um"], before_rms_um=before, after_rms_um=after)
        if machine_id in diagnoses:
            d = diagnoses[machine_id]
            line += f"   {d['effects']}; {d['before']:.2f} -> {d['after']:.2f}"
            figures["diagnosis"] = d
        print(line, file=out)
        truth = _truth_effects(truth_dir, machine_id)
        if truth is not None:
            print(f"  {'':<12}{'':>38}   simulator truth, for comparison: {truth}", file=out)
        summary["machines"][machine_id] = figures
    _, drift = wh.sql(
        "SELECT machine_id, component, version, straightness_um, change_um, change_um_per_year"
        " FROM component_history WHERE change_um IS NOT NULL"
        " ORDER BY abs(change_um_per_year) DESC NULLS LAST LIMIT 5"
    )
    if drift:
        print("", file=out)
        print("  largest drift between the campaigns (component straightness, view component_history):", file=out)
        for machine_id, component, version, pv, change, rate in drift:
            rate_text = "-" if rate is None else f"{rate:+.1f} um/year"
            print(f"    {machine_id} {component}: {pv:7.2f} um at v{version}, {change:+.2f} um ({rate_text})", file=out)
        summary["drift"] = [list(r) for r in drift]
    _, due = wh.sql(
        "SELECT machine_id, strftime(due_at, '%Y-%m-%d'), due_component, due_component_drift_um_per_year"
        " FROM recalibration ORDER BY due_at, machine_id"
    )
    if due:
        print("", file=out)
        print("  recalibration schedule (view recalibration):", file=out)
        for machine_id, due_at, component, rate in due:
            why = f"drift of {component} {rate:.1f} um/year" if rate else f"{component}: yearly interval"
            print(f"    {machine_id} due {due_at} ({why})", file=out)
        summary["recalibration"] = [list(r) for r in due]
    _, rejections = wh.sql("SELECT path, reason FROM rejections ORDER BY rejected_at")
    print("", file=out)
    print(f"  {len(rejections)} file(s) refused and kept in quarantine:", file=out)
    for path, reason in rejections:
        print(f"    {reason}", file=out)
        summary["rejections"].append({"path": path, "reason": reason})
    print("", file=out)
    print("  diag before/after: RMS of the held-out diagonal runs' straightness, uncompensated and", file=out)
    print("  after the straightness-only model's correction (diagonals are not used by the fit).", file=out)
    print("  closed loop: effects the straightness-only model lacks, found in the residual of every run;", file=out)
    print("  errors by cross-validation over runs. Details: truerail diagnose --machine ID --report DIR", file=out)
    print(f"  Next: truerail --home {home} sql \"SELECT * FROM runs LIMIT 5\"; truerail --home {home} ui", file=out)
    return summary


def _truth_effects(truth_dir: Path, machine_id: str) -> str | None:
    """What the simulator put into the machine (read here for display only: the pipeline and
    the diagnosis never see it)."""
    from simulator import load_truth
    from simulator.effects import effect_key

    try:
        truth = load_truth(truth_dir, machine_id)
    except (FileNotFoundError, KeyError, ValueError):
        return None
    keys = [effect_key(e).replace(":", " ", 1).replace(":", " offset ") + f" ({_truth_size(e)})"
            for e in truth.effects]
    return ", ".join(keys) if keys else "none"


#: Each simulated effect's size as the diagnosis reports it: (field, unit).
_SIZE_FIELDS = {"Squareness": ("urad", "urad"), "Thermal": ("um_per_c", "um/degC"), "Reversal": ("um", "um"),
                "Periodic": ("amplitude_um", "um"), "Load": ("um", "um"), "Abbe": ("urad", "urad")}


#: The smallest size of each effect that the diagnosis is tested to find (issue 4's realistic
#: sizes: tests/test_diagnosis.py holds it to 95 % of the simulated machines from these up). The
#: demo's fleet draws some effects below them (simulator.fleet: thermal from 0.5 um/°C, abbe
#: from 5 urad), and a miss there is no fault of the diagnosis; the truth line says so.
_TESTED_FLOOR = {"Squareness": 20.0, "Thermal": 1.5, "Reversal": 4.0, "Periodic": 2.0, "Load": 6.0, "Abbe": 10.0}


def _truth_size(effect) -> str:
    """``"2.76 um, period 244 mm"`` style size of a simulated effect, to set a miss against it,
    with ``", under the tested floor F"`` when it is smaller than :data:`_TESTED_FLOOR`."""
    name = type(effect).__name__
    field, unit = _SIZE_FIELDS[name]
    size = getattr(effect, field)
    text = f"{size:.3g} {unit}"
    if hasattr(effect, "period_mm"):
        text += f", period {effect.period_mm:.0f} mm"
    if abs(size) < _TESTED_FLOOR[name]:
        text += f", under the tested floor {_TESTED_FLOOR[name]:g}"
    return text


def _latest_diagnoses(home: str, machine_ids) -> dict[str, dict]:
    """Per machine, the closed-loop figures of the latest diagnosis materialisation."""
    import dagster as dg

    from pipelines.instance import instance_for

    instance = instance_for(home)
    out = {}
    for machine_id in machine_ids:
        records = instance.fetch_materializations(
            dg.AssetRecordsFilter(asset_key=dg.AssetKey("machine_diagnosis"), asset_partitions=[machine_id]),
            limit=1,
        ).records
        if not records:
            continue
        meta = records[0].asset_materialization.metadata
        out[machine_id] = {
            "effects": meta["effects"].value,
            "before": float(meta["error_before_rms_um"].value),
            "after": float(meta["error_after_rms_um"].value),
        }
    return out


def _num(value) -> str:
    return "-" if value is None else f"{float(value):.2f}"
