"""Warehouse: ingest (validated, idempotent, atomic), views, read paths, SQL, model registry.

Test data are small v1 runs built here with numpy -> pyarrow -> CSV/Parquet (not the simulator),
so every expected count below is known exactly.
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import schemas
from schemas.v1 import POINT_SCHEMA
import warehouse
import warehouse.ingest as wingest
from warehouse import (FileOutcome, IngestReport, ModelIntegrityError, ReadOnlySQLError,
                       UnknownMachineError, UnknownModelError, Warehouse)
from warehouse.layout import Layout, resolve_home

UTC = dt.timezone.utc
T0 = dt.datetime(2024, 5, 2, 8, 0, tzinfo=UTC)
#: Fixed coordinates of the non-moving axes of the generated straightness runs, mm.  Negative
#: on purpose: other tools use other origins.
FIXED_MM = {"X": -1200.0, "Y": 350.0, "Z": -640.0}


# ---------------------------------------------------------------------------------------------
# data helpers
# ---------------------------------------------------------------------------------------------
def run_table(machine: str, run: str, *, axis: str = "X", direction: str = "Y", n: int = 8,
              seed: int = 0, start: dt.datetime = T0, length_mm: float = 1400.0,
              temperature: bool = True, instrument: str | None = "XL-80 s/n 42") -> pa.Table:
    """One straightness run: ``n`` forward then ``n`` reverse points, POINT_SCHEMA.

    Positions are unevenly spaced (ISO 230-2); error = a bow + a set-up line + noise, in um.
    """
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(0.0, length_mm, n))
    s[0], s[-1] = 0.0, length_mm
    pos = np.concatenate([s, s[::-1]])
    m = 2 * n
    coords = {a: np.full(m, FIXED_MM[a]) for a in "XYZ"}
    coords[axis] = pos - 700.0
    err = (12.0 * np.sin(np.pi * pos / length_mm) + 0.004 * pos + 1.5
           + rng.normal(0.0, 0.3, m)).round(4)
    times = [start + dt.timedelta(seconds=20 * i) for i in range(m)]
    temp = (20.0 + 0.001 * np.arange(m)).round(3) if temperature else [None] * m
    return pa.table({
        "machine_id": [machine] * m, "run_id": [run] * m,
        "measured_at": pa.array(times, pa.timestamp("us", tz="UTC")),
        "test": ["straightness"] * m, "axis": [axis] * m, "direction": [direction] * m,
        "x_mm": coords["X"], "y_mm": coords["Y"], "z_mm": coords["Z"], "error_um": err,
        "travel": ["forward"] * n + ["reverse"] * n,
        "temperature_c": pa.array(temp, pa.float64()),
        "condition": ["no_load"] * m, "instrument": pa.array([instrument] * m, pa.string()),
    }, schema=POINT_SCHEMA)


def fmt_time(t: dt.datetime, offset_h: int) -> str:
    return t.astimezone(dt.timezone(dt.timedelta(hours=offset_h))).isoformat()


def write_csv(table: pa.Table, path: Path, *, offset_h: int = 0, shuffle_seed: int | None = None,
              override: dict | None = None) -> Path:
    """Write a v1 table as CSV (floats with repr, timestamps ISO 8601 with a +hh:mm offset).

    ``override``: ``{(row_index, column): raw text}`` cells written verbatim (to make bad files).
    """
    rows = table.to_pylist()
    order = list(range(len(rows)))
    if shuffle_seed is not None:
        np.random.default_rng(shuffle_seed).shuffle(order)
    override = override or {}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(table.column_names)
        for i in order:
            out = []
            for c in table.column_names:
                v = rows[i][c]
                if (i, c) in override:
                    out.append(override[(i, c)])
                elif v is None:
                    out.append("")
                elif isinstance(v, dt.datetime):
                    out.append(fmt_time(v, offset_h))
                elif isinstance(v, float):
                    out.append(repr(v))
                else:
                    out.append(str(v))
            w.writerow(out)
    return path


def write_parquet(table: pa.Table, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


def tree_digest(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under root."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def dump(wh: Warehouse) -> dict:
    """Everything a user sees of the stored data (catalog + points), deterministically ordered."""
    out = {}
    for name, order in [("points", "machine_id, run_id, measured_at, travel"),
                        ("runs", "machine_id, run_id"), ("machines", "machine_id"),
                        ("rejections", "path, reason")]:
        out[name] = wh.sql(f"SELECT * FROM {name} ORDER BY {order}")
    return out


@pytest.fixture
def home(tmp_path) -> Path:
    return tmp_path / "home"


@pytest.fixture
def wh(home) -> Warehouse:
    return Warehouse(home)


def fleet_files(root: Path) -> dict[str, Path]:
    """Three good files: M01 (2 runs, CSV at +02:00), M01 (1 run, Parquet), M02 (2 runs, CSV)."""
    a = pa.concat_tables([run_table("M01", "R001", seed=1),
                          run_table("M01", "R002", axis="Y", direction="Z", seed=2,
                                    start=T0 + dt.timedelta(hours=1), n=11)])
    b = run_table("M01", "R003", axis="Z", direction="X", seed=3, n=6,
                  start=T0 + dt.timedelta(days=1), temperature=False, instrument=None)
    c = pa.concat_tables([run_table("M02", "A-1", seed=4, n=9),
                          run_table("M02", "A-2", axis="X", direction="Z", seed=5, n=7,
                                    start=T0 + dt.timedelta(hours=3))])
    return {"a": write_csv(a, root / "a.csv", offset_h=2, shuffle_seed=0),
            "b": write_parquet(b, root / "sub" / "b.parquet"),
            "c": write_csv(c, root / "c.csv")}


# points per file: a = 2*8 + 2*11 = 38, b = 2*6 = 12, c = 2*9 + 2*7 = 32
N_A, N_B, N_C = 38, 12, 32


# ---------------------------------------------------------------------------------------------
# layout
# ---------------------------------------------------------------------------------------------
def test_home_resolution_explicit_then_env_then_cwd(tmp_path, monkeypatch):
    monkeypatch.setenv("TRUERAIL_HOME", str(tmp_path / "env"))
    assert resolve_home(tmp_path / "x") == tmp_path / "x"
    assert resolve_home() == tmp_path / "env"
    monkeypatch.delenv("TRUERAIL_HOME")
    monkeypatch.chdir(tmp_path)
    assert resolve_home() == tmp_path / ".truerail"
    lay = Layout.resolve(tmp_path / "h")
    assert lay.run_file_rel("M01", "R1", "abcdef0123456789") == \
        "points/machine_id=M01/R1-abcdef012345.parquet"
    assert lay.model_file_rel("M01", 3) == "models/M01/v0003.json"
    with pytest.raises(ValueError, match="machine_id"):
        lay.run_file_rel("../etc", "R1", "ab" * 32)


# ---------------------------------------------------------------------------------------------
# ingest: counts, idempotency
# ---------------------------------------------------------------------------------------------
def test_ingest_counts_exact(tmp_path, wh):
    files = fleet_files(tmp_path / "in")
    report = wh.ingest([tmp_path / "in"])
    assert isinstance(report, IngestReport) and report.ok
    by = {Path(f.path).name: f for f in report.files}
    assert set(by) == {"a.csv", "b.parquet", "c.csv"}
    assert all(isinstance(f, FileOutcome) and f.status == "landed" for f in report.files)
    assert (by["a.csv"].n_runs_new, by["a.csv"].n_points_new) == (2, N_A)
    assert (by["b.parquet"].n_runs_new, by["b.parquet"].n_points_new) == (1, N_B)
    assert by["c.csv"].machines == ("M02",)
    assert report.n_points_new == N_A + N_B + N_C

    assert wh.sql("SELECT count(*) FROM points")[1] == [(N_A + N_B + N_C,)]
    assert wh.sql("SELECT count(*) FROM runs")[1] == [(5,)]
    assert wh.sql("SELECT machine_id, n_runs, n_points FROM machines ORDER BY 1")[1] == \
        [("M01", 3, N_A + N_B), ("M02", 2, N_C)]
    assert wh.machines() == ["M01", "M02"]
    # contracts §4 columns
    cols, _ = wh.sql("SELECT * FROM points LIMIT 0")
    assert cols == list(POINT_SCHEMA.names) + ["ingested_at"]
    cols, _ = wh.sql("SELECT * FROM runs LIMIT 0")
    assert cols[:9] == ["machine_id", "run_id", "test", "axis", "direction", "n_points",
                        "first_at", "last_at", "ingested_at"]
    # per-run facts: R002 has 11 points per pass, starts at T0 + 1 h, 2 * 11 points 20 s apart
    r2 = wh.sql("SELECT axis, direction, n_points, n_forward, n_reverse, first_at, last_at, "
                "temperature_min_c, temperature_max_c, source_path FROM runs "
                "WHERE run_id = 'R002'")[1][0]
    assert r2[:5] == ("Y", "Z", 22, 11, 11)
    assert r2[5] == T0 + dt.timedelta(hours=1)
    assert r2[6] == T0 + dt.timedelta(hours=1, seconds=20 * 21)
    assert r2[7:9] == (20.0, 20.021)
    assert r2[9] == str(files["a"])
    # the values survive exactly (CSV written at +02:00 and shuffled)
    want = run_table("M01", "R002", axis="Y", direction="Z", seed=2,
                     start=T0 + dt.timedelta(hours=1), n=11)
    got = wh.sql("SELECT measured_at, travel, y_mm, error_um FROM points WHERE run_id = 'R002' "
                 "ORDER BY measured_at")[1]
    assert [g[0] for g in got] == want.column("measured_at").to_pylist()
    assert [g[3] for g in got] == want.column("error_um").to_pylist()
    # optional columns absent/null stay null
    assert wh.sql("SELECT count(*) FROM points WHERE run_id = 'R003' AND temperature_c IS NULL "
                  "AND instrument IS NULL")[1] == [(N_B,)]
    # one Parquet file per machine per ingested file: <run_id>-<hash12>.parquet for one run,
    # <first run_id>+<n more>-<hash12 of the runs' hashes>.parquet for several
    h = dict(wh.sql("SELECT run_id, content_hash FROM runs")[1])

    def seg(*runs):
        return hashlib.sha256(b"truerail-segment-v1\0" +
                              "".join(h[r] for r in runs).encode()).hexdigest()[:12]

    names = {p.relative_to(wh.home / "points").as_posix()
             for p in (wh.home / "points").rglob("*.parquet")}
    assert names == {f"machine_id=M01/R001+1-{seg('R001', 'R002')}.parquet",
                     f"machine_id=M01/R003-{h['R003'][:12]}.parquet",
                     f"machine_id=M02/A-1+1-{seg('A-1', 'A-2')}.parquet"}
    assert wh.sql("SELECT count(DISTINCT file_path) FROM runs")[1] == [(3,)]


def test_reingest_is_a_noop(tmp_path, wh):
    files = fleet_files(tmp_path / "in")
    wh.ingest([tmp_path / "in"])
    before_tree = tree_digest(wh.home / "points")
    before = dump(wh)
    again = wh.ingest([tmp_path / "in"])
    assert [f.status for f in again.files] == ["unchanged"] * 3
    assert again.ok and again.n_points_new == 0
    # same runs in another form and row order: read, hashed, found present
    t = pq.read_table(files["b"])
    write_csv(t, tmp_path / "other" / "b_as.csv", offset_h=-5, shuffle_seed=3)
    write_parquet(pa.concat_tables([t.slice(5), t.slice(0, 5)]), tmp_path / "other" / "b2.parquet")
    other = wh.ingest([tmp_path / "other"])
    assert [f.status for f in other.files] == ["unchanged", "unchanged"]
    assert tree_digest(wh.home / "points") == before_tree
    assert dump(wh) == before
    log = wh.sql("SELECT status, count(*) FROM ingest_log GROUP BY 1 ORDER BY 1")[1]
    assert log == [("landed", 3), ("unchanged", 5)]


def test_csv_and_parquet_forms_give_the_same_content_hash(tmp_path):
    t = pa.concat_tables([run_table("M9", "R1", seed=7), run_table("M9", "R2", seed=8)])
    p_csv = write_csv(t, tmp_path / "x.csv", offset_h=9, shuffle_seed=1)
    p_pq = write_parquet(t.take(np.random.default_rng(2).permutation(t.num_rows)),
                         tmp_path / "x.parquet")
    h_csv = wingest.run_content_hashes(schemas.read_v1(p_csv).table)
    h_pq = wingest.run_content_hashes(schemas.read_v1(p_pq).table)
    assert set(h_csv) == {("M9", "R1"), ("M9", "R2")}
    assert h_csv == h_pq
    assert len(set(h_csv.values())) == 2
    # one changed cell (0.0001 um) changes that run's hash only
    err = t.column("error_um").to_numpy().copy()
    err[3] += 1e-4
    h2 = wingest.run_content_hashes(t.set_column(9, "error_um", pa.array(err)))
    assert h2[("M9", "R1")] != h_csv[("M9", "R1")] and h2[("M9", "R2")] == h_csv[("M9", "R2")]


# ---------------------------------------------------------------------------------------------
# refusals
# ---------------------------------------------------------------------------------------------
def test_changed_content_under_same_run_id_refuses_whole_file(tmp_path, wh):
    fleet_files(tmp_path / "in")
    wh.ingest([tmp_path / "in"])
    before_tree, before = tree_digest(wh.home / "points"), dump(wh)
    changed = run_table("M02", "A-2", axis="X", direction="Z", seed=99, n=7,
                        start=T0 + dt.timedelta(hours=3))
    fresh = run_table("M02", "A-3", seed=6)  # new run in the same file: must not land either
    bad = write_csv(pa.concat_tables([fresh, changed]), tmp_path / "late" / "c_v2.csv")
    report = wh.ingest([bad])
    (out,) = report.files
    assert not report.ok and out.status == "refused" and out.n_points_new == 0
    assert "run M02/A-2 already ingested from" in out.reason
    assert str(tmp_path / "in" / "c.csv") in out.reason
    assert "with different content; re-ingest under a new run_id" in out.reason
    assert tree_digest(wh.home / "points") == before_tree
    after = dump(wh)
    assert {k: v for k, v in after.items() if k != "rejections"} == \
        {k: v for k, v in before.items() if k != "rejections"}
    rej = wh.sql("SELECT path, reason, kind, sha256, stored_path FROM rejections")[1]
    assert len(rej) == 1 and rej[0][0] == str(bad) and rej[0][2] == "conflict"
    stored = Path(rej[0][4])
    assert stored.parent == wh.home / "rejected" and stored.read_bytes() == bad.read_bytes()
    assert rej[0][3] == hashlib.sha256(bad.read_bytes()).hexdigest()
    assert "re-ingest under a new run_id" in Path(str(stored) + ".reason.txt").read_text()


def test_mixed_folder_lands_good_and_quarantines_bad(tmp_path, wh):
    folder = tmp_path / "mixed"
    fleet_files(folder)
    base = run_table("M03", "B1", seed=11)
    err_col = base.column_names.index("error_um")
    # NaN in error_um, data row 4
    write_csv(base, folder / "bad_nan.csv", override={(3, "error_um"): "nan"})
    # naive timestamp (no UTC offset), data row 2
    write_csv(base, folder / "bad_naive.csv", override={(1, "measured_at"): "2024-05-02T08:00:20"})
    # error written in mm: a position (mm) in the error column, data row 6
    mm = base.column("error_um").to_numpy().copy()
    mm[5] = 8250.0
    write_parquet(base.set_column(err_col, "error_um", pa.array(mm)), folder / "bad_mm.parquet")
    (folder / "notes.txt").write_text("ignored: not a v1 file name")
    # errors written in mm (values ~0.01): plausible but suspicious -> lands with a warning
    as_mm = run_table("M04", "W1", seed=12)
    as_mm = as_mm.set_column(err_col, "error_um",
                             pa.array((as_mm.column("error_um").to_numpy() * 1e-3).round(7)))
    write_csv(as_mm, folder / "warn_mm.csv")

    report = wh.ingest([folder])
    status = {Path(f.path).name: f for f in report.files}
    assert set(status) == {"a.csv", "b.parquet", "c.csv", "bad_nan.csv", "bad_naive.csv",
                           "bad_mm.parquet", "warn_mm.csv"}
    assert sorted(n for n, f in status.items() if f.status == "landed") == \
        ["a.csv", "b.parquet", "c.csv", "warn_mm.csv"]
    (warning,) = status["warn_mm.csv"].warnings
    assert "suspect_mm" in warning
    assert wh.sql("SELECT n_warnings FROM ingest_log WHERE path LIKE '%warn_mm.csv'")[1] == [(1,)]
    assert not report.ok
    r_nan, r_naive, r_mm = (status[n].reason for n in ("bad_nan.csv", "bad_naive.csv",
                                                       "bad_mm.parquet"))
    assert "row 4" in r_nan and "error_um" in r_nan and "nan" in r_nan.lower()
    assert "row 2" in r_naive and "measured_at" in r_naive
    assert "row 6" in r_mm and "error_um" in r_mm and "8250" in r_mm
    # none of the bad points entered; the good ones did
    assert wh.sql("SELECT count(*) FROM points")[1] == [(N_A + N_B + N_C + 16,)]
    assert wh.sql("SELECT count(*) FROM points WHERE machine_id = 'M03'")[1] == [(0,)]
    rows = wh.sql("SELECT path, reason, error_row, error_column, stored_path FROM rejections "
                  "ORDER BY path")[1]
    assert [Path(r[0]).name for r in rows] == ["bad_mm.parquet", "bad_naive.csv", "bad_nan.csv"]
    assert [(r[2], r[3]) for r in rows] == [(6, "error_um"), (2, "measured_at"), (4, "error_um")]
    for path, reason, _, _, stored in rows:
        assert Path(stored).read_bytes() == Path(path).read_bytes()
        assert reason in Path(stored + ".reason.txt").read_text()
    # again: no duplicate rejection rows, no new copies, nothing else changes
    kept = tree_digest(wh.home / "rejected")
    before = dump(wh)
    again = wh.ingest([folder])
    assert sorted(f.status for f in again.files) == ["refused"] * 3 + ["unchanged"] * 4
    assert dump(wh) == before and tree_digest(wh.home / "rejected") == kept
    # a fixed version of a refused file lands
    fixed = write_csv(base, folder / "bad_nan.csv")
    (out,) = wh.ingest([fixed]).files
    assert (out.status, out.n_points_new) == ("landed", 16)
    assert wh.sql("SELECT count(*) FROM rejections")[1] == [(3,)]


def test_explicit_non_v1_file_and_missing_path_are_refused(tmp_path, wh):
    txt = tmp_path / "readme.txt"
    txt.write_text("hello")
    report = wh.ingest([txt, tmp_path / "nope.csv"])
    a, b = report.files
    assert a.status == "refused" and "unsupported file type '.txt'" in a.reason
    assert b.status == "refused" and "no such file" in b.reason
    assert wh.sql("SELECT count(*) FROM rejections")[1] == [(1,)]  # nothing to keep for b


def test_ingesting_the_home_reads_only_its_landing_folder(tmp_path, wh):
    files = fleet_files(tmp_path / "in")
    wh.ingest([files["a"]])
    shutil.copyfile(files["c"], wh.layout.landing_dir / "c.csv")
    (wh.home / "rejected" / "stray.csv").write_bytes(files["c"].read_bytes())
    report = wh.ingest([wh.home])  # points/, rejected/, models/ are the warehouse's own files
    assert [(Path(f.path).name, f.status) for f in report.files] == [("c.csv", "landed")]
    assert wh.sql("SELECT count(*) FROM points")[1] == [(N_A + N_C,)]


# ---------------------------------------------------------------------------------------------
# atomicity and recovery
# ---------------------------------------------------------------------------------------------
def test_crash_between_parquet_write_and_commit_leaves_nothing_visible(tmp_path, wh, monkeypatch):
    files = fleet_files(tmp_path / "in")
    wh.ingest([files["a"]])
    before_tree, before = tree_digest(wh.home / "points"), dump(wh)

    class Crash(RuntimeError):
        pass

    def crash(layout, batch):
        assert batch.files_written and all(p.exists() for p in batch.files_written)
        raise Crash("power cut")

    monkeypatch.setattr(wingest, "_before_catalog_commit", crash)
    with pytest.raises(Crash):
        wh.ingest([files["c"]])
    monkeypatch.undo()
    # the run files are on disk but not referenced: invisible to every reader
    orphans = set(tree_digest(wh.home / "points")) - set(before_tree)
    assert len(orphans) == 1 and all("machine_id=M02/" in o for o in orphans)
    assert dump(wh) == before
    assert dump(Warehouse(wh.home)) == before
    with duckdb.connect(str(wh.db_path), read_only=True) as con:
        assert con.execute("SELECT count(*) FROM points").fetchall() == [(N_A,)]
    with pytest.raises(UnknownMachineError):
        wh.points("M02")
    # a stray temp file from an interrupted write goes too
    tmp = wh.home / "points" / "machine_id=M01" / ".R009-000000000000.parquet.123.tmp"
    tmp.write_bytes(b"partial")
    report = wh.ingest([files["c"]])
    assert [f.status for f in report.files] == ["landed"]
    assert not tmp.exists()
    assert wh.sql("SELECT count(*) FROM points")[1] == [(N_A + N_C,)]
    assert set(tree_digest(wh.home / "points")) == set(before_tree) | orphans


def test_recover_removes_orphans_on_open(tmp_path, wh):
    files = fleet_files(tmp_path / "in")
    wh.ingest([files["b"]])
    orphan = wh.home / "points" / "machine_id=M01" / "R777-0123456789ab.parquet"
    shutil.copyfile(next((wh.home / "points").rglob("*.parquet")), orphan)
    removed = wh.recover()
    assert removed == [orphan] and not orphan.exists()
    assert wh.sql("SELECT count(*) FROM points")[1] == [(N_B,)]


# ---------------------------------------------------------------------------------------------
# read paths
# ---------------------------------------------------------------------------------------------
def test_points_reads_only_that_machines_files(tmp_path, wh, monkeypatch):
    fleet_files(tmp_path / "in")
    wh.ingest([tmp_path / "in"])
    # corrupt every M02 file: M01 must not notice (no fleet scan)
    for p in (wh.home / "points" / "machine_id=M02").glob("*.parquet"):
        p.write_bytes(b"garbage")
    opened = []
    real = pq.read_table

    def spy(path, *a, **k):
        opened.append(Path(path))
        return real(path, *a, **k)

    monkeypatch.setattr(warehouse.api.pq, "read_table", spy)
    t = wh.points("M01")
    assert len(opened) == 2 and all(p.parent.name == "machine_id=M01" for p in opened)
    assert t.num_rows == N_A + N_B
    assert t.schema.names == list(POINT_SCHEMA.names) + ["ingested_at"]
    assert t.schema.field("measured_at").type == pa.timestamp("us", tz="UTC")
    assert set(t.column("machine_id").to_pylist()) == {"M01"}
    assert sorted(set(t.column("run_id").to_pylist())) == ["R001", "R002", "R003"]
    # same numbers as written
    want = run_table("M01", "R003", axis="Z", direction="X", seed=3, n=6,
                     start=T0 + dt.timedelta(days=1), temperature=False, instrument=None)
    r3 = t.filter(pa.compute.equal(t.column("run_id"), "R003"))
    assert r3.column("error_um").to_pylist() == want.column("error_um").to_pylist()
    assert r3.column("z_mm").to_pylist() == want.column("z_mm").to_pylist()
    with pytest.raises(UnknownMachineError, match="M99"):
        wh.points("M99")
    runs = wh.runs("M01")
    assert runs.column("run_id").to_pylist() == ["R001", "R002", "R003"]  # by first_at
    assert wh.verify("M01") == []
    (problem,) = wh.verify("M02")
    assert "unreadable (2 run(s))" in problem


def test_sql_is_read_only(tmp_path, wh):
    fleet_files(tmp_path / "in")
    wh.ingest([tmp_path / "in"])
    before = dump(wh)
    for q in ["INSERT INTO catalog_runs SELECT * FROM catalog_runs",
              "DELETE FROM log_rejections", "DROP VIEW points", "CREATE TABLE x (a INT)",
              f"COPY (SELECT 1) TO '{tmp_path / 'x.csv'}'", "ATTACH ':memory:' AS m",
              "SELECT 1; UPDATE catalog_runs SET n_points = 0", "SET threads = 1",
              "PRAGMA enable_profiling"]:
        with pytest.raises(ReadOnlySQLError, match="read-only"):
            wh.sql(q)
    assert not (tmp_path / "x.csv").exists()
    assert dump(wh) == before
    cols, rows = wh.sql("WITH r AS (SELECT * FROM runs) SELECT machine_id, sum(n_points) "
                        "FROM r GROUP BY 1 ORDER BY 1")
    assert cols == ["machine_id", "sum(n_points)"] and rows == [("M01", N_A + N_B), ("M02", N_C)]
    assert wh.sql("SELECT count(*) FROM points WHERE machine_id = ?", ["M02"])[1] == [(N_C,)]
    with pytest.raises(ValueError, match="syntax"):
        wh.sql("SELEC 1")


def test_outside_read_only_client_sees_views_and_moved_home_heals(tmp_path, wh):
    fleet_files(tmp_path / "in")
    wh.ingest([tmp_path / "in"])
    with duckdb.connect(str(wh.db_path), read_only=True) as con:
        for view, n in [("points", N_A + N_B + N_C), ("runs", 5), ("machines", 2),
                        ("rejections", 0), ("ingest_log", 3), ("model_versions", 0)]:
            assert con.execute(f"SELECT count(*) FROM {view}").fetchall() == [(n,)], view
    moved = tmp_path / "moved"
    shutil.move(str(wh.home), str(moved))
    wh2 = Warehouse(moved)  # views are re-created for the new absolute path
    assert wh2.sql("SELECT count(*) FROM points")[1] == [(N_A + N_B + N_C,)]
    with duckdb.connect(str(moved / "warehouse.duckdb"), read_only=True) as con:
        paths = [r[0] for r in con.execute("SELECT file_path FROM runs").fetchall()]
        assert all(p.startswith(str(moved) + "/") for p in paths)
        assert con.execute("SELECT count(*) FROM points").fetchall() == [(N_A + N_B + N_C,)]


def test_empty_warehouse_has_typed_views(wh):
    cols, rows = wh.sql("SELECT * FROM points")
    assert cols == list(POINT_SCHEMA.names) + ["ingested_at"] and rows == []
    assert wh.sql("SELECT count(*) FROM runs")[1] == [(0,)]
    assert wh.machines() == []


# ---------------------------------------------------------------------------------------------
# concurrency
# ---------------------------------------------------------------------------------------------
def _hold(script: str, ready: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)],
                            cwd=Path(__file__).resolve().parents[1])
    for _ in range(400):
        if ready.exists():
            return proc
        if proc.poll() is not None:
            raise RuntimeError("helper process died")
        import time
        time.sleep(0.025)
    proc.kill()
    raise RuntimeError("helper process did not get ready")


def test_readers_retry_while_another_process_holds_duckdb(tmp_path, wh):
    fleet_files(tmp_path / "in")
    wh.ingest([tmp_path / "in"])
    ready = tmp_path / "ready"
    proc = _hold(f"""
        import duckdb, time, pathlib
        con = duckdb.connect({str(wh.db_path)!r})   # read-write: locks the file
        pathlib.Path({str(ready)!r}).touch()
        time.sleep(1.0)
        con.close()
    """, ready)
    try:
        # opens fail with DuckDB's lock conflict until the other process closes, then succeed
        assert wh.sql("SELECT count(*) FROM runs")[1] == [(5,)]
        assert proc.poll() is not None or proc.wait(5) == 0
    finally:
        proc.kill()
        proc.wait()
    quick = Warehouse(wh.home, timeout_s=0.3)
    ready.unlink()
    proc = _hold(f"""
        import duckdb, time, pathlib
        con = duckdb.connect({str(wh.db_path)!r})
        pathlib.Path({str(ready)!r}).touch()
        time.sleep(3.0)
    """, ready)
    try:
        with pytest.raises(warehouse.WarehouseBusy, match="locked"):
            quick.sql("SELECT 1")
    finally:
        proc.kill()
        proc.wait()


def test_writers_serialise_on_the_file_lock(tmp_path, wh):
    files = fleet_files(tmp_path / "in")
    ready = tmp_path / "ready"
    proc = _hold(f"""
        import fcntl, os, time, pathlib
        fd = os.open({str(wh.layout.lock_path)!r}, os.O_RDWR | os.O_CREAT)
        fcntl.flock(fd, fcntl.LOCK_EX)
        pathlib.Path({str(ready)!r}).touch()
        time.sleep(3.0)
    """, ready)
    try:
        with pytest.raises(warehouse.WarehouseBusy, match="another process"):
            Warehouse(wh.home, timeout_s=0.3).ingest([files["a"]])
        # readers do not need the writer lock
        assert wh.sql("SELECT count(*) FROM points")[1] == [(0,)]
    finally:
        proc.kill()
        proc.wait()
    assert wh.ingest([files["a"]]).files[0].status == "landed"


# ---------------------------------------------------------------------------------------------
# model registry
# ---------------------------------------------------------------------------------------------
def _model(scale: float = 1.0) -> dict:
    return {"components": {"XY": {"knots_mm": np.linspace(0, 1000, 5),
                                  "coef_um": np.array([0.0, 1.5, -2.25, 0.5]) * scale}},
            "degree": np.int64(3)}


def test_registry_versions_immutable_hashed_idempotent(wh):
    v1 = wh.register_model("M01", "bspline", _model(), run_ids=["R2", "R1"], noise_um=0.42,
                           stats={"rms_um": 0.5})
    assert v1 == 1
    again = wh.register_model("M01", "bspline", _model(), run_ids=["R1", "R2"], noise_um=0.42,
                              stats={"rms_um": 0.5})
    assert again == 1  # identical content to the latest: same version, nothing written
    art1 = (wh.home / "models" / "M01" / "v0001.json").read_bytes()
    v2 = wh.register_model("M01", "bspline", _model(2.0), run_ids=["R1", "R2", "R3"],
                           noise_um=0.40, stats={"rms_um": 0.3}, parent_version=1,
                           effects=[{"effect": "squareness", "plane": "XY",
                                     "parameters": {"urad": 41.8}}])
    assert v2 == 2
    assert wh.register_model("M02", "poly7", _model(), run_ids=["Q"], noise_um=1.0,
                             stats={}) == 1
    # v1's artefact is untouched; re-registering v1's content on top of v2 is a new version
    assert (wh.home / "models" / "M01" / "v0001.json").read_bytes() == art1
    assert wh.register_model("M01", "bspline", _model(), run_ids=["R1", "R2"], noise_um=0.42,
                             stats={"rms_um": 0.5}) == 3

    latest = wh.load_model("M01")
    assert latest["version"] == 3 and latest["run_ids"] == ["R1", "R2"]
    m2 = wh.load_model("M01", 2)
    assert m2["method"] == "bspline" and m2["parent_version"] == 1 and m2["n_runs"] == 3
    assert m2["model"]["components"]["XY"]["coef_um"] == [0.0, 3.0, -4.5, 1.0]
    assert m2["effects"][0]["parameters"]["urad"] == 41.8
    assert latest["content_hash"] == wh.load_model("M01", 1)["content_hash"]

    rows = wh.sql("SELECT machine_id, version, method, n_runs, noise_um, parent_version "
                  "FROM model_versions ORDER BY 1, 2")[1]
    assert rows == [("M01", 1, "bspline", 2, 0.42, None), ("M01", 2, "bspline", 3, 0.40, 1),
                    ("M01", 3, "bspline", 2, 0.42, None), ("M02", 1, "poly7", 1, 1.0, None)]
    mv = wh.model_versions("M01")
    assert [r["version"] for r in mv] == [1, 2, 3]
    assert mv[1]["effects"][0]["effect"] == "squareness"
    assert Path(mv[0]["artifact_path"]) == wh.home / "models" / "M01" / "v0001.json"

    with pytest.raises(UnknownModelError, match="M77"):
        wh.load_model("M77")
    with pytest.raises(UnknownModelError, match="version 9"):
        wh.load_model("M01", 9)
    with pytest.raises(UnknownModelError, match="parent_version 5"):
        wh.register_model("M02", "poly7", _model(3.0), run_ids=["Q"], noise_um=1.0, stats={},
                          parent_version=5)
    with pytest.raises(ValueError, match="stats.rms_um"):
        wh.register_model("M02", "poly7", _model(), run_ids=["Q"], noise_um=1.0,
                          stats={"rms_um": float("nan")})
    # tampering is detected
    p = wh.home / "models" / "M01" / "v0002.json"
    art = json.loads(p.read_text())
    art["model"]["components"]["XY"]["coef_um"][1] = 3.5
    p.write_text(json.dumps(art))
    with pytest.raises(ModelIntegrityError, match="does not match"):
        wh.load_model("M01", 2)
    assert wh.load_model("M01", 1)["version"] == 1


def test_registry_orphan_artefact_from_crash_is_removed(wh, monkeypatch):
    import warehouse.registry as wreg

    def boom(*a, **k):
        raise RuntimeError("crash before catalog commit")

    monkeypatch.setattr(wreg, "_before_model_commit", boom)
    with pytest.raises(RuntimeError, match="crash"):
        wh.register_model("M01", "bspline", _model(), run_ids=["R1"], noise_um=0.1, stats={})
    monkeypatch.undo()
    assert (wh.home / "models" / "M01" / "v0001.json").exists()
    assert wh.model_versions() == []
    assert wh.register_model("M01", "bspline", _model(2.0), run_ids=["R1"], noise_um=0.1,
                             stats={}) == 1
    assert wh.load_model("M01")["model"]["components"]["XY"]["coef_um"][1] == 3.0
