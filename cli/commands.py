"""The ``truerail`` commands: argument handling and printing only; the work is in the packages."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from cli import output
from cli.main import EXIT_PARTIAL, CommandError


#: Warnings printed per ingested file; the rest are counted (a file of one-pass runs warns per run).
MAX_WARNINGS_SHOWN = 5


def _warehouse(home: str):
    from warehouse import Warehouse

    return Warehouse(home)


def cmd_ingest(home: str, args: argparse.Namespace) -> int:
    missing = [p for p in args.paths if not Path(p).exists()]
    if missing:
        raise CommandError(f"no such file or folder: {missing[0]}")
    report = _warehouse(home).ingest(args.paths)
    refused = [f for f in report.files if f.status == "refused"]
    for f in report.files:
        if f.status == "landed":
            print(f"landed     {f.path}  ({f.n_runs_new} new runs, {f.n_points_new} points)")
        elif f.status == "unchanged":
            print(f"unchanged  {f.path}  (every run already in the warehouse)")
        else:
            print(f"refused    {f.path}")
        warnings = list(getattr(f, "warnings", ()) or ())
        # Warnings go to stdout: stderr carries only the one-line reason of a refusal (contracts §3).
        for warning in warnings[:MAX_WARNINGS_SHOWN]:
            print(f"  warning: {warning}")
        if len(warnings) > MAX_WARNINGS_SHOWN:
            print(f"  ... and {len(warnings) - MAX_WARNINGS_SHOWN} more warnings for {f.path} "
                  "(all are in the ingest_log view)")
    if not report.files:
        raise CommandError(f"no v1 file (.csv, .parquet) in {', '.join(args.paths)}")
    if refused:
        first = refused[0]
        more = f" (and {len(refused) - 1} more refused file(s); see the rejections view)" if len(refused) > 1 else ""
        output.fail(f"refused {first.path}: {first.reason}{more}")
        return EXIT_PARTIAL
    return 0


def cmd_sql(home: str, args: argparse.Namespace) -> int:
    columns, rows = _warehouse(home).sql(args.query)
    if args.csv:
        output.csv_rows(columns, rows)
    elif args.json:
        output.json_rows(columns, rows)
    else:
        output.table(columns, rows)
    return 0


def cmd_fit(home: str, args: argparse.Namespace) -> int:
    from service.modeling import fit_model, register

    wh = _warehouse(home)
    machine_ids = [args.machine] if args.machine else wh.machines()
    if not machine_ids:
        raise CommandError("the warehouse holds no machine yet: run 'truerail ingest PATH' first")
    # Every machine is fitted before anything is registered: a machine that cannot be fitted
    # refuses the command and leaves the registry as it was.
    pending = []
    for machine_id in machine_ids:
        try:
            pending.append(fit_model(wh, machine_id, method=args.method))
        except ValueError as exc:
            raise CommandError(f"machine {machine_id}: {exc}; nothing registered") from exc
    rows = []
    for p in pending:
        r = register(wh, p)
        rows.append(
            [
                r.machine_id,
                r.version,
                r.method,
                r.n_runs,
                round(r.noise_um, 3),
                _fmt(r.figures.get("holdout_before_rms_um")),
                _fmt(r.figures.get("holdout_after_rms_um")),
                len(p.outliers),
            ]
        )
    output.table(
        ["machine_id", "version", "method", "n_runs", "noise_um", "diag_before_rms_um", "diag_after_rms_um",
         "reading_errors_left_out"],
        rows,
    )
    for p in pending:
        for note in p.outliers[:MAX_WARNINGS_SHOWN]:
            print(f"  {p.machine_id}: {note}")
        if len(p.outliers) > MAX_WARNINGS_SHOWN:
            print(f"  {p.machine_id}: ... and {len(p.outliers) - MAX_WARNINGS_SHOWN} more reading errors left out")
    return 0


def _fmt(value):
    return None if value is None else round(float(value), 2)


def cmd_diagnose(home: str, args: argparse.Namespace) -> int:
    from service.diagnose import diagnose_machine

    outcome = diagnose_machine(_warehouse(home), args.machine, apply=args.apply, report_dir=args.report)
    if args.apply:
        for e in outcome.report.get("not_applied") or []:
            place = " ".join(str(e[k]) for k in ("plane", "component", "offset_axis") if k in e)
            print(f"not applied: {e['effect']} {place}: {e['reason']}", file=sys.stderr)
    if args.json:
        print(json.dumps(outcome.report, indent=2, sort_keys=False))
        return 0
    from reports.diagnosis import report_text

    print(report_text(outcome.report), end="")
    if outcome.applied_version is not None:
        print(f"\nregistered as model version {outcome.applied_version} (parent {outcome.report['model_version']})")
    elif args.apply and len(outcome.report.get("not_applied") or []) < len(outcome.report["effects"]):
        print(f"\nnothing new to apply: model version {outcome.report['model_version']} already includes these effects")
    elif args.apply and outcome.report["effects"]:
        print("\nnothing to apply: no effect found is identifiable")
    elif args.apply:
        print("\nnothing to apply: no effect found")
    for path in outcome.files:
        print(f"wrote {path}")
    return 0


def cmd_predict(home: str, args: argparse.Namespace) -> int:
    from service.predict import predict_file

    predict_file(_warehouse(home), args.machine, args.points, version=args.version, out=args.out)
    return 0


def cmd_export(home: str, args: argparse.Namespace) -> int:
    from service.export import export_tables

    folder = export_tables(
        _warehouse(home), args.machine, args.format, args.out, version=args.version,
        pitch_mm=args.pitch_mm, max_correction_um=args.max_correction_um,
    )
    manifest = json.loads((folder / "export.json").read_text())
    print(f"exported {len(manifest['tables'])} tables of {args.machine} v{manifest['version']} to {folder}")
    print(f"  largest correction {manifest['max_correction_um']:.1f} um (limit {manifest['safe_limit_um']:g} um); "
          f"model not representable as tables: max {manifest['unrepresented_max_um']:.2f} um")
    for t in manifest.get("terms", []):
        if t["state_dependent"]:
            place = t.get("plane") or t.get("component") or ""
            print(f"  {t['term']} {place}: held at the reference state (20 °C, no load, mean of both directions); "
                  f"it changes by up to {t['state_change_max_um']:.1f} um with the state: the controller's own "
                  f"compensation must carry that part (see export.json)")
    return 0


def cmd_demo(home: str, args: argparse.Namespace) -> int:
    from service.demo import run_demo

    run_demo(home, n_machines=args.machines, seed=args.seed, out=sys.stdout)
    return 0


def cmd_ui(home: str, args: argparse.Namespace) -> int:
    from pipelines.instance import dagster_home

    env = dict(os.environ, TRUERAIL_HOME=home, DAGSTER_HOME=str(dagster_home(home)))
    command = [sys.executable, "-m", "dagster", "dev", "-m", "pipelines.definitions", "-p", str(args.port)]
    print(f"Dagster UI on http://127.0.0.1:{args.port} (warehouse {home}); Ctrl-C to stop", flush=True)
    try:
        return subprocess.call(command, env=env)
    except KeyboardInterrupt:
        return 0
