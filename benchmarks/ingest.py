"""Ingest throughput: validated ingest against DuckDB's raw ``read_csv`` -> Parquet ``COPY``.

Target (issue 2): validated ingest at no less than half the speed of the raw copy of the same
files, for a fleet of at least 200 machines. Both are measured in this run, on this machine.
The baseline copies file by file, as the ingest works (one file is the unit that lands or is
refused); a single glob COPY of all files, faster still, is printed beside it for reference.

    uv run python -m benchmarks.ingest [--machines 200] [--seed 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import duckdb

#: Issue 2: validated ingest must reach at least this fraction of the raw copy's speed.
TARGET_RATIO = 0.5


def raw_copy_seconds(files: list[Path], out_dir: Path) -> float:
    """DuckDB reading each CSV and writing it to Parquet, one COPY per file (no validation)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    con = duckdb.connect()
    t0 = time.perf_counter()
    for i, f in enumerate(files):
        con.execute(
            f"COPY (SELECT * FROM read_csv('{f}', header=true)) TO '{out_dir / f'{i}.parquet'}' (FORMAT parquet)"
        )
    seconds = time.perf_counter() - t0
    con.close()
    return seconds


def raw_glob_copy_seconds(folder: Path, out: Path) -> float:
    """DuckDB reading every CSV of ``folder`` in one statement and writing one Parquet file:
    the fastest raw copy (all files in one pass, no per-file unit of work)."""
    con = duckdb.connect()
    t0 = time.perf_counter()
    con.execute(f"COPY (SELECT * FROM read_csv('{folder}/*.csv', header=true)) TO '{out}' (FORMAT parquet)")
    seconds = time.perf_counter() - t0
    con.close()
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--machines", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)

    from simulator import simulate_fleet
    from warehouse import Warehouse

    with tempfile.TemporaryDirectory(prefix="truerail-bench-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        manifest = simulate_fleet(tmp / "landing", tmp / "truth", n_machines=args.machines, seed=args.seed, file_format="csv")
        sim_s = time.perf_counter() - t0
        files = sorted(Path(f) for f in manifest.files)
        n_points = manifest.n_points
        print(f"fleet: {args.machines} machines, {len(files)} files, {n_points} points (simulated in {sim_s:.1f} s)")

        raw_s = raw_copy_seconds(files, tmp / "raw")
        glob_s = raw_glob_copy_seconds(tmp / "landing", tmp / "all.parquet")
        wh = Warehouse(tmp / "home")
        t0 = time.perf_counter()
        report = wh.ingest([str(f) for f in files])
        ingest_s = time.perf_counter() - t0
        landed = sum(f.status == "landed" for f in report.files)
        if landed != len(files):
            raise SystemExit(f"benchmark invalid: only {landed} of {len(files)} files landed")

        raw_pps, glob_pps, ingest_pps = n_points / raw_s, n_points / glob_s, n_points / ingest_s
        ratio = ingest_pps / raw_pps
        print(f"duckdb read_csv -> parquet COPY, per file  : {raw_s:8.2f} s  {raw_pps:12,.0f} points/s  (baseline)")
        print(f"duckdb read_csv -> parquet COPY, one glob  : {glob_s:8.2f} s  {glob_pps:12,.0f} points/s")
        print(f"truerail validated ingest (per file)       : {ingest_s:8.2f} s  {ingest_pps:12,.0f} points/s  "
              f"ratio {ratio:.2f} (vs one glob: {ingest_pps / glob_pps:.2f})")
        print(f"target: ratio >= {TARGET_RATIO} against the per-file COPY (the same unit of work: each file "
              f"read, checked and stored whole): {'met' if ratio >= TARGET_RATIO else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
