"""Ingest of format-v1 files into the warehouse: validated, idempotent, atomic, fast.

Per file (CSV or Parquet; folders are walked recursively):

1. The file's sha256 is computed.  A file already recorded as landed/unchanged with that sha256 is
   ``unchanged`` at once (runs are immutable, so nothing it holds can be missing).
2. ``schemas.read_v1`` reads and validates it (every rule of contracts §1).  A ``FormatError``
   refuses the file.
3. The rows are put in *canonical order* with one vectorised multi-key sort (machine_id, run_id,
   measured_at, travel, x, y, z, error, then the remaining columns), which both groups them by run
   and makes the order independent of the file's row order.  Each run
   ``(machine_id, run_id)`` gets a content hash (sha256) over its canonically encoded columns, so a
   run has the same hash whether it came as CSV or Parquet and in whatever row order.
4. Against the run catalog: a run already stored with the same hash is skipped; a run id stored
   with a *different* hash refuses the *whole* file (runs are immutable; "re-ingest under a new
   run_id").  A file whose runs are all present is ``unchanged``.
5. The new runs of a file are written, per machine, to ONE Parquet file
   ``points/machine_id=<M>/<run_id>-<hash12>.parquet`` (a single run: its run_id and content
   hash, as in DESIGN.md; several: ``<first run_id>+<n more>-<hash12 of their hashes>``) through a
   temporary file and ``os.replace``.  Deviation from DESIGN.md's "one file per run": a Parquet
   file costs ~0.5-1 ms of fixed writer overhead, and fleets of many small runs (the simulator
   writes ~65 runs of ~60 points per machine file) then spent more time opening files than
   DuckDB's whole CSV -> Parquet COPY; runs remain the unit of identity, idempotency and conflict
   in the catalog, and a file holds exactly the runs one ingest added together; the batch's files are made durable (one ``syncfs``, else
   ``fsync`` per file and folder, see ``make_durable``); then the catalog rows (``catalog_runs``,
   ``log_ingest``, ``log_rejections``) and the ``points`` view are committed in ONE DuckDB
   transaction.  Commits are batched: every ``COMMIT_INTERVAL_S`` seconds or more (see
   ``_Batch.due``) and at the end, always at file boundaries, so a file is atomic: all its new runs
   become visible together or not at all.

Steps 1-3 are a pure function of the file and run in ``READ_WORKERS`` threads, up to
``READ_AHEAD`` files ahead; step 4 runs sequentially in input order (so "first file wins" is
deterministic); Parquet writes run in ``WRITE_WORKERS`` threads and are awaited before the commit.

A crash between the Parquet writes and the commit leaves unreferenced Parquet files; the ``points``
view only reads files referenced by the committed catalog, so they are invisible, and ``recover()``
(run at the start of every ingest, under the writer lock) deletes them.

Refused files are copied unchanged to ``rejected/<sha12>-<name>`` with ``<...>.reason.txt`` and a
row in ``log_rejections`` (view ``rejections``); none of their points enter.  Re-ingesting an
identical refused file refuses it again without a second rejection row (same sha256 and reason).

The whole call holds the writer lock (writers serialise across processes); each DuckDB connection
is short (one per commit), so readers only wait for the commits themselves.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import threading
import time
from collections import deque
from collections.abc import Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import schemas

from . import db
from .layout import TMP_SUFFIX, Layout, check_id

#: File name endings read as format v1 (case-insensitive): those ``schemas`` reads (CSV, also
#: compressed, and Parquet).
try:
    from schemas.readers import CSV_SUFFIXES as _CSV, PARQUET_SUFFIXES as _PQ

    SUFFIXES: tuple[str, ...] = tuple(_CSV) + tuple(_PQ)
except ImportError:  # pragma: no cover - schemas without its readers module
    SUFFIXES = (".csv", ".parquet")


def _has_v1_suffix(name: str) -> bool:
    return name.lower().endswith(SUFFIXES)
#: Upper bound (s) on how long processed files wait for their catalog commit.  Each commit opens
#: DuckDB, re-creates the views and checkpoints (~20-50 ms); committing at most every 2 s keeps
#: that below a few % of ingest time for fleets of small files while readers still see new data
#: within seconds.
COMMIT_INTERVAL_S = 2.0
#: Minimum ratio of batch time to commit time (see ``_Batch.due``): commits cost <= ~10 %.
COMMIT_COST_RATIO = 10.0
#: Files read/validated/canonicalised concurrently, and how many may be loaded ahead of the
#: sequential decision stage (bounds memory to ~READ_AHEAD files).  pyarrow releases the GIL in
#: its readers, kernels and writers, so two workers overlap one file's Python-level work with
#: another's native work; more gains little on the 2-core reference machine.
READ_WORKERS = 2
READ_AHEAD = 3
#: Threads writing Parquet files (compression runs outside the GIL), and how many file writes may
#: wait in their queue before the decision stage blocks (memory bound: each holds its runs'
#: tables, ~1-5 MB for 10-50k points).
WRITE_WORKERS = 2
MAX_PENDING_WRITES = 16
#: Parquet codec for point files.  zstd is DuckDB/pyarrow-native (no extension needed); at its
#: default level it costs about the same time as snappy on float columns and stores ~30 % less.
PARQUET_COMPRESSION = "zstd"
#: Read size for file hashing.
_HASH_CHUNK = 1 << 20
#: Tag hashed before every run's data: changing the canonical encoding must change this tag.
_HASH_TAG = b"truerail-run-content-v1\0"

#: Columns that lead the canonical order (after machine_id, run_id); the remaining v1 columns
#: follow in schema order.  measured_at first gives chronological files.
_LEAD_SORT = ("machine_id", "run_id", "measured_at", "travel", "x_mm", "y_mm", "z_mm", "error_um")


# --------------------------------------------------------------------------------------------
# public result types
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FileOutcome:
    """What happened to one input file.

    status: ``"landed"`` (new runs stored), ``"unchanged"`` (every run already stored with the
    same content) or ``"refused"`` (nothing stored; ``reason`` says why).
    """

    path: str
    status: str
    reason: str | None = None
    n_runs_new: int = 0
    n_points_new: int = 0
    machines: tuple[str, ...] = ()
    sha256: str | None = None
    warnings: tuple[str, ...] = ()


@dataclass
class IngestReport:
    """Outcomes of one ``ingest`` call, in input order."""

    files: list[FileOutcome] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when no file was refused."""
        return all(f.status != "refused" for f in self.files)

    def _with(self, status: str) -> list[FileOutcome]:
        return [f for f in self.files if f.status == status]

    @property
    def landed(self) -> list[FileOutcome]:
        return self._with("landed")

    @property
    def unchanged(self) -> list[FileOutcome]:
        return self._with("unchanged")

    @property
    def refused(self) -> list[FileOutcome]:
        return self._with("refused")

    @property
    def n_runs_new(self) -> int:
        return sum(f.n_runs_new for f in self.files)

    @property
    def n_points_new(self) -> int:
        return sum(f.n_points_new for f in self.files)

    def summary(self) -> str:
        return (f"{len(self.files)} file(s): {len(self.landed)} landed, "
                f"{len(self.unchanged)} unchanged, {len(self.refused)} refused; "
                f"{self.n_runs_new} new run(s), {self.n_points_new} new point(s)")


# --------------------------------------------------------------------------------------------
# test seam
# --------------------------------------------------------------------------------------------
def _before_catalog_commit(layout: Layout, batch: "_Batch") -> None:
    """Called after a batch's Parquet files are durable and before its catalog commit.

    Does nothing.  Tests monkeypatch it (``warehouse.ingest._before_catalog_commit``) to raise and
    so simulate a crash between the two steps.
    """


# --------------------------------------------------------------------------------------------
# canonical form and content hash of runs
# --------------------------------------------------------------------------------------------
def _schema() -> pa.Schema:
    return db.point_schema()


def canonical_sort_keys(schema: pa.Schema) -> list[tuple[str, str, str]]:
    """Sort keys (all v1 columns, nulls last) that put any row set in one canonical order."""
    names = [f.name for f in schema]
    lead = [c for c in _LEAD_SORT if c in names]
    return [(c, "ascending", "at_end") for c in lead + [c for c in names if c not in lead]]


def canonical_table(table: pa.Table) -> pa.Table:
    """The v1 columns of ``table`` cast to POINT_SCHEMA, rows in canonical order (see module doc)."""
    schema = _schema()
    missing = [f.name for f in schema if f.name not in table.column_names]
    if missing:
        raise ValueError(f"table lacks v1 column(s) {missing}")
    table = table.select([f.name for f in schema]).cast(schema)
    if table.num_rows == 0:
        return table
    idx = pc.sort_indices(table, sort_keys=canonical_sort_keys(schema))
    return table.take(idx).combine_chunks()


def _column_encoding(arr: pa.Array) -> tuple[bytes, np.ndarray, np.ndarray | None, bytes]:
    """Canonical byte encoding of a whole (unchunked) column, sliceable by row.

    Returns ``(kind, mask, values, data)``: ``mask`` uint8 (n,) 1 = null; for fixed-width columns
    ``values`` is an (n,) array of canonical values (nulls as 0, -0.0 as +0.0) and ``data`` empty;
    for strings ``values`` is the (n+1,) int64 offsets into ``data`` (UTF-8 bytes, nulls as "").
    """
    t = arr.type
    mask = np.asarray(arr.is_null().to_numpy(zero_copy_only=False), dtype=np.uint8)
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        filled = pc.fill_null(arr, "").cast(pa.large_string())
        if isinstance(filled, pa.ChunkedArray):
            filled = filled.combine_chunks()
        bufs = filled.buffers()
        offs = np.frombuffer(bufs[1], dtype=np.int64)[filled.offset:filled.offset + len(filled) + 1]
        data = bufs[2].to_pybytes() if bufs[2] is not None else b""
        return b"s", mask, offs.astype(np.int64), data
    if pa.types.is_timestamp(t):
        vals = pc.fill_null(arr.cast(pa.timestamp("us", tz=t.tz)).cast(pa.int64()), 0)
        return b"t", mask, np.asarray(vals.to_numpy(zero_copy_only=False), dtype="<i8"), b""
    if pa.types.is_floating(t):
        vals = np.asarray(pc.fill_null(arr.cast(pa.float64()), 0.0).to_numpy(zero_copy_only=False),
                          dtype="<f8")
        return b"f", mask, vals + 0.0, b""  # + 0.0 maps -0.0 to +0.0 (IEEE 754)
    if pa.types.is_integer(t) or pa.types.is_boolean(t):
        vals = pc.fill_null(arr.cast(pa.int64()), 0)
        return b"i", mask, np.asarray(vals.to_numpy(zero_copy_only=False), dtype="<i8"), b""
    raise TypeError(f"no canonical encoding for column type {t}")


def _run_hashes(table: pa.Table, starts: np.ndarray, ends: np.ndarray) -> list[str]:
    """sha256 of each run ``table[starts[i]:ends[i]]`` of a canonically ordered table.

    Hashed per run, in this order: ``_HASH_TAG``; the row count (int64 LE); the column names and
    encoding kinds; the null masks of all columns (uint8, column-major); the canonical values of
    the fixed-width columns (int64/float64 LE, column-major); the byte lengths of the string
    values (int64 LE, column-major); the UTF-8 bytes of each string column.  Column order is
    POINT_SCHEMA's.  Stacking the columns makes it a few hash updates per run, not per column.
    """
    encs = [(name, _column_encoding(table.column(name).combine_chunks()))
            for name in table.column_names]
    header = b"".join(name.encode() + b"\0" + enc[0] + b"\0" for name, enc in encs)
    masks = np.stack([enc[1] for _, enc in encs])  # (k, n) uint8
    fixed = [enc[2].view("<i8") if enc[0] == b"f" else enc[2]
             for _, enc in encs if enc[0] != b"s"]
    fixed_m = np.stack(fixed) if fixed else np.zeros((0, table.num_rows), "<i8")  # (kf, n)
    strs = [(enc[2], enc[3]) for _, enc in encs if enc[0] == b"s"]
    lengths = (np.stack([np.diff(offs) for offs, _ in strs]).astype("<i8") if strs
               else np.zeros((0, table.num_rows), "<i8"))  # (ks, n)
    out = []
    for s, e in zip(starts.tolist(), ends.tolist()):
        h = hashlib.sha256(_HASH_TAG)
        h.update((e - s).to_bytes(8, "little"))
        h.update(header)
        h.update(masks[:, s:e].tobytes())
        h.update(fixed_m[:, s:e].tobytes())
        h.update(lengths[:, s:e].tobytes())
        for offs, data in strs:
            h.update(data[offs[s]:offs[e]])
        out.append(h.hexdigest())
    return out


def run_content_hashes(table: pa.Table) -> dict[tuple[str, str], str]:
    """Content hash of every run ``(machine_id, run_id)`` in a v1 table (any row order)."""
    return {(r.machine_id, r.run_id): r.content_hash for r in prepare_runs(table)}


@dataclass
class PreparedRun:
    """One run of an input file in canonical form, with its catalog facts."""

    machine_id: str
    run_id: str
    content_hash: str
    table: pa.Table  # canonical rows of this run (POINT_SCHEMA)
    n_forward: int
    n_reverse: int
    test: str | None
    axis: str | None
    direction: str | None
    condition: str | None
    instrument: str | None
    first_at: _dt.datetime | None
    last_at: _dt.datetime | None
    temperature_min_c: float | None
    temperature_max_c: float | None

    @property
    def n_points(self) -> int:
        return self.table.num_rows


_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)


def _per_run_distinct(col: pa.ChunkedArray | pa.Array, run_of_row: np.ndarray, n_runs: int
                      ) -> list[str | None]:
    """Per run, its distinct non-null values of a string column, sorted and joined by ','.

    Vectorised: one dictionary encoding and one ``np.unique`` over (run, code) pairs.
    """
    enc = pc.dictionary_encode(col)
    if isinstance(enc, pa.ChunkedArray):
        enc = enc.combine_chunks()
    words = enc.dictionary.to_pylist()
    codes = np.asarray(pc.fill_null(enc.indices, -1).to_numpy(zero_copy_only=False),
                       dtype=np.int64)
    k = len(words) + 1
    pairs = np.unique(run_of_row * k + (codes + 1))
    out: list[list[str]] = [[] for _ in range(n_runs)]
    for run, code in zip((pairs // k).tolist(), (pairs % k - 1).tolist()):
        if code >= 0:
            out[run].append(words[code])
    return [",".join(sorted(v)) if v else None for v in out]


def prepare_runs(table: pa.Table) -> list[PreparedRun]:
    """Split a validated v1 table into runs in canonical form, with per-run catalog facts.

    One sort, then vectorised per-run reductions (``np.*.reduceat``); no per-point Python loop.
    """
    t = canonical_table(table)
    n = t.num_rows
    if n == 0:
        return []
    m = t.column("machine_id").combine_chunks()
    r = t.column("run_id").combine_chunks()
    if n > 1:
        change = np.logical_or(
            pc.not_equal(m.slice(1), m.slice(0, n - 1)).to_numpy(zero_copy_only=False),
            pc.not_equal(r.slice(1), r.slice(0, n - 1)).to_numpy(zero_copy_only=False))
        starts = np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.int64)
    else:
        starts = np.zeros(1, dtype=np.int64)
    ends = np.append(starts[1:], n).astype(np.int64)
    n_runs = len(starts)
    run_of_row = np.repeat(np.arange(n_runs, dtype=np.int64), ends - starts)
    hashes = _run_hashes(t, starts, ends)

    travel = t.column("travel")
    n_fwd = np.add.reduceat(pc.equal(travel, "forward").to_numpy(zero_copy_only=False)
                            .astype(np.int64), starts)
    n_rev = np.add.reduceat(pc.equal(travel, "reverse").to_numpy(zero_copy_only=False)
                            .astype(np.int64), starts)
    at_us = np.asarray(t.column("measured_at").cast(pa.int64()).to_numpy(), dtype=np.int64)
    first_us = np.minimum.reduceat(at_us, starts).tolist()
    last_us = np.maximum.reduceat(at_us, starts).tolist()
    temp = np.asarray(pc.fill_null(t.column("temperature_c"), np.nan).to_numpy(), dtype=float)
    t_min = np.fmin.reduceat(temp, starts)  # fmin/fmax skip NaN (= missing temperature)
    t_max = np.fmax.reduceat(temp, starts)
    distinct = {c: _per_run_distinct(t.column(c), run_of_row, n_runs)
                for c in ("test", "axis", "direction", "condition", "instrument")}

    def opt(v: float) -> float | None:
        return None if np.isnan(v) else float(v)

    out = []
    for i, (s, e, h) in enumerate(zip(starts.tolist(), ends.tolist(), hashes)):
        out.append(PreparedRun(
            machine_id=check_id("machine_id", m[s].as_py()),
            run_id=check_id("run_id", r[s].as_py()),
            content_hash=h,
            table=t.slice(s, e - s),
            n_forward=int(n_fwd[i]),
            n_reverse=int(n_rev[i]),
            test=distinct["test"][i],
            axis=distinct["axis"][i],
            direction=distinct["direction"][i],
            condition=distinct["condition"][i],
            instrument=distinct["instrument"][i],
            first_at=_EPOCH + _dt.timedelta(microseconds=first_us[i]),
            last_at=_EPOCH + _dt.timedelta(microseconds=last_us[i]),
            temperature_min_c=opt(t_min[i]),
            temperature_max_c=opt(t_max[i]),
        ))
    return out


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------
def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _load_syncfs():
    """Linux ``syncfs(2)`` (flush one filesystem), or None where unavailable."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.syncfs
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


_SYNCFS = _load_syncfs() if os.name == "posix" else None


def make_durable(files: Sequence[Path]) -> None:
    """Make ``files`` (already renamed into place) and their directory entries durable.

    One ``syncfs`` of their filesystem when available (a batch of hundreds of small run files
    costs one flush instead of one ``fsync`` each: per-file fsync dominated ingest time for fleets
    of small runs), else ``fsync`` of each file and directory.  Called before the catalog commit
    that makes the files visible, so a crash can never expose a file whose data is not on disk.
    """
    if not files:
        return
    if _SYNCFS is not None:
        fd = os.open(files[0].parent, os.O_RDONLY)
        try:
            if _SYNCFS(fd) == 0:
                return
        finally:
            os.close(fd)
    for f in files:
        fd = os.open(f, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    for d in {f.parent for f in files}:
        _fsync_dir(d)


def _tmp_name(final: Path) -> Path:
    return final.with_name(f".{final.name}.{os.getpid()}{TMP_SUFFIX}")


def write_atomic_bytes(final: Path, data: bytes) -> None:
    """Write ``data`` to ``final`` via a temporary file, fsync and ``os.replace``."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(final)
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, final)
    _fsync_dir(final.parent)


def segment_hash(runs: Sequence[PreparedRun]) -> str:
    """Content hash of a run file: the run's own hash for one run, else sha256 of the runs'
    hashes in canonical (run_id) order."""
    if len(runs) == 1:
        return runs[0].content_hash
    return hashlib.sha256(b"truerail-segment-v1\0" +
                          "".join(r.content_hash for r in runs).encode()).hexdigest()


def _write_run_parquet(final: Path, runs: Sequence[PreparedRun]) -> None:
    """Write runs (one machine, canonical order) to one Parquet file via a temporary name and
    ``os.replace``; durable at ``make_durable``.  Key-value metadata records the run hashes."""
    tmp = _tmp_name(final)
    table = runs[0].table if len(runs) == 1 else pa.concat_tables([r.table for r in runs])
    meta = dict(table.schema.metadata or {})
    meta[b"truerail.format"] = b"v1"
    meta[b"truerail.runs"] = json.dumps(
        {r.run_id: r.content_hash for r in runs}, sort_keys=True).encode()
    pq.write_table(table.replace_schema_metadata(meta), str(tmp),
                   compression=PARQUET_COMPRESSION)
    os.replace(tmp, final)


def expand_paths(paths: Iterable[str | os.PathLike[str]], layout: Layout | None = None
                 ) -> list[tuple[Path, bool]]:
    """Input files as ``(absolute path, given explicitly)``, folders walked recursively.

    Inside folders only ``*.csv`` / ``*.parquet`` (any case) are taken, hidden files and folders
    are skipped, and so are the warehouse's own folders (everything under ``home`` except
    ``landing/``).  Duplicates are dropped, first occurrence wins; folder contents are sorted.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    seen: set[Path] = set()
    out: list[tuple[Path, bool]] = []

    def add(p: Path, explicit: bool) -> None:
        if p not in seen:
            seen.add(p)
            out.append((p, explicit))

    def internal(p: Path) -> bool:
        if layout is None:
            return False
        try:
            rel = p.relative_to(layout.home)
        except ValueError:
            return False
        return not (rel.parts and rel.parts[0] == layout.landing_dir.name)

    for raw in paths:
        p = Path(os.path.abspath(os.fspath(raw)))
        if p.is_dir():
            for root, dirs, files in os.walk(p):
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                for name in sorted(files):
                    fp = Path(root) / name
                    if (not name.startswith(".") and _has_v1_suffix(name)
                            and not internal(fp)):
                        add(fp, False)
        else:
            add(p, True)
    return out


# --------------------------------------------------------------------------------------------
# state of one ingest call
# --------------------------------------------------------------------------------------------
@dataclass
class _Known:
    content_hash: str
    source_path: str
    ingested_at: _dt.datetime


@dataclass
class _State:
    runs: dict[tuple[str, str], _Known]
    good_shas: dict[str, tuple[str, ...]]  # sha256 -> machines, of files landed/unchanged
    rejection_keys: set[tuple[str, str]]  # (sha256, reason)
    dirs: set[Path] = field(default_factory=set)  # machine folders known to exist
    write_slots: threading.BoundedSemaphore = field(
        default_factory=lambda: threading.BoundedSemaphore(MAX_PENDING_WRITES))

    @classmethod
    def load(cls, con) -> "_State":
        runs = {(m, r): _Known(h, s, t) for m, r, h, s, t in con.execute(
            "SELECT machine_id, run_id, content_hash, source_path, ingested_at "
            "FROM catalog_runs").fetchall()}
        good: dict[str, tuple[str, ...]] = {}
        for sha, machines in con.execute(
                "SELECT sha256, machines FROM log_ingest WHERE status IN ('landed', 'unchanged') "
                "AND sha256 IS NOT NULL").fetchall():
            good.setdefault(sha, tuple(machines or ()))
        keys = set(con.execute("SELECT sha256, reason FROM log_rejections").fetchall())
        return cls(runs, good, keys)


@dataclass
class _Batch:
    runs: list[dict] = field(default_factory=list)
    logs: list[dict] = field(default_factory=list)
    rejections: list[dict] = field(default_factory=list)
    files_written: list[Path] = field(default_factory=list)
    writes: list[Future] = field(default_factory=list)
    started: float = field(default_factory=time.monotonic)

    def empty(self) -> bool:
        return not (self.runs or self.logs or self.rejections)

    def due(self, last_commit_s: float) -> bool:
        """Commit now?  After ``COMMIT_INTERVAL_S``, stretched to ``COMMIT_COST_RATIO`` times the
        previous commit's duration (commits grow with the catalog: the points view lists every
        run file), so commits stay below ~1/COMMIT_COST_RATIO of the ingest time."""
        wait = max(COMMIT_INTERVAL_S, COMMIT_COST_RATIO * last_commit_s)
        return not self.empty() and time.monotonic() - self.started >= wait


_RUN_COLS = pa.schema([
    ("machine_id", pa.string()), ("run_id", pa.string()), ("content_hash", pa.string()),
    ("file_rel", pa.string()), ("n_points", pa.int64()), ("n_forward", pa.int64()),
    ("n_reverse", pa.int64()), ("test", pa.string()), ("axis", pa.string()),
    ("direction", pa.string()), ("condition", pa.string()), ("instrument", pa.string()),
    ("first_at", pa.timestamp("us", tz="UTC")), ("last_at", pa.timestamp("us", tz="UTC")),
    ("temperature_min_c", pa.float64()), ("temperature_max_c", pa.float64()),
    ("source_path", pa.string()), ("source_sha256", pa.string()),
    ("ingested_at", pa.timestamp("us", tz="UTC")),
])
_LOG_COLS = pa.schema([
    ("path", pa.string()), ("sha256", pa.string()), ("status", pa.string()),
    ("reason", pa.string()), ("n_runs_new", pa.int64()), ("n_points_new", pa.int64()),
    ("machines", pa.list_(pa.string())), ("n_warnings", pa.int64()),
    ("warnings", pa.list_(pa.string())), ("at", pa.timestamp("us", tz="UTC")),
])
_REJ_COLS = pa.schema([
    ("path", pa.string()), ("reason", pa.string()), ("rejected_at", pa.timestamp("us", tz="UTC")),
    ("sha256", pa.string()), ("stored_rel", pa.string()), ("kind", pa.string()),
    ("error_row", pa.int64()), ("error_column", pa.string()), ("error_value", pa.string()),
    ("error_rule", pa.string()),
])


def _insert(con, table_name: str, rows: list[dict], schema: pa.Schema) -> None:
    if not rows:
        return
    arrow = pa.Table.from_pylist(rows, schema=schema)
    view = f"_new_{table_name}"
    con.register(view, arrow)
    try:
        cols = ", ".join(f'"{c}"' for c in schema.names)
        con.execute(f"INSERT INTO {table_name} ({cols}) SELECT {cols} FROM {view}")
    finally:
        con.unregister(view)


def _commit(layout: Layout, batch: _Batch) -> float:
    """Make the batch durable and visible in one transaction; return the seconds it took."""
    if batch.empty():
        return 0.0
    t0 = time.monotonic()
    for fut in batch.writes:
        fut.result()  # re-raises a failed write: nothing of this batch is committed
    make_durable(batch.files_written)
    _before_catalog_commit(layout, batch)
    with db.connect(layout, _views_later=True) as con, db.transaction(con):
        _insert(con, "catalog_runs", batch.runs, _RUN_COLS)
        _insert(con, "log_ingest", batch.logs, _LOG_COLS)
        _insert(con, "log_rejections", batch.rejections, _REJ_COLS)
        db.refresh_views(con, layout)
    return time.monotonic() - t0


# --------------------------------------------------------------------------------------------
# recovery
# --------------------------------------------------------------------------------------------
def recover(layout: Layout, con) -> list[Path]:
    """Delete files no committed catalog row references; return what was removed.

    Covers run Parquet files and temporary files under ``points/``, model artefacts under
    ``models/`` and kept copies under ``rejected/`` (left by a crash before their commit).  Must be
    called with the writer lock held (``db.connect(read_only=False)`` holds it) and no write of
    this process pending.
    """
    removed: list[Path] = []
    referenced = {r[0] for r in con.execute("SELECT file_rel FROM catalog_runs").fetchall()}
    referenced |= {r[0] for r in con.execute("SELECT artifact_rel FROM catalog_models").fetchall()}
    for (rel,) in con.execute("SELECT stored_rel FROM log_rejections").fetchall():
        referenced.add(rel)
        referenced.add(layout.reason_rel(rel))
    for top in (layout.points_dir, layout.models_dir, layout.rejected_dir):
        if not top.exists():
            continue
        for root, _dirs, files in os.walk(top):
            for name in files:
                p = Path(root) / name
                if layout.rel(p) not in referenced:
                    try:
                        p.unlink()
                        removed.append(p)
                    except FileNotFoundError:
                        pass
    return removed


# --------------------------------------------------------------------------------------------
# ingest
# --------------------------------------------------------------------------------------------
def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


def _log(batch: _Batch, path: str, sha: str | None, status: str, reason: str | None = None,
         n_runs: int = 0, n_points: int = 0, machines: Sequence[str] = (),
         warnings: Sequence[str] = ()) -> None:
    batch.logs.append(dict(path=path, sha256=sha, status=status, reason=reason,
                           n_runs_new=n_runs, n_points_new=n_points, machines=list(machines),
                           n_warnings=len(warnings), warnings=list(warnings), at=_now()))


def _keep_copy(layout: Layout, path: Path, sha: str, reason: str) -> str:
    """Copy a refused file to ``rejected/`` (atomically) and add its reason; return the rel path.

    The same bytes refused again under another path or reason share the copy; the reason file
    then lists every reason, one block per refusal.
    """
    rel = layout.rejected_rel(sha, path.name)
    final = layout.abs(rel)
    final.parent.mkdir(parents=True, exist_ok=True)
    if not final.exists():
        tmp = _tmp_name(final)
        shutil.copyfile(path, tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, final)
    reason_path = layout.abs(layout.reason_rel(rel))
    previous = reason_path.read_bytes() + b"\n" if reason_path.exists() else b""
    write_atomic_bytes(reason_path, previous + (
        f"file    {path}\nsha256  {sha}\nrefused {_now().isoformat(timespec='seconds')}\n"
        f"reason  {reason}\n").encode())
    return rel


def _refuse(layout: Layout, state: _State, batch: _Batch, path: Path, sha: str | None,
            reason: str, kind: str, err: Exception | None = None,
            warnings: Sequence[str] = (), machines: Sequence[str] = ()) -> FileOutcome:
    spath = str(path)
    if sha is not None and (sha, reason) not in state.rejection_keys:
        try:
            rel = _keep_copy(layout, path, sha, reason)
        except OSError as exc:  # e.g. the file vanished since it was read: refuse, keep nothing
            reason = f"{reason} (no copy kept: {exc.strerror or exc})"
        else:
            value = getattr(err, "value", None)
            row = getattr(err, "row", None)
            batch.rejections.append(dict(
                path=spath, reason=reason, rejected_at=_now(), sha256=sha, stored_rel=rel,
                kind=kind, error_row=int(row) if isinstance(row, (int, np.integer)) else None,
                error_column=getattr(err, "column", None),
                error_value=None if value is None else repr(value),
                error_rule=getattr(err, "rule", None)))
            state.rejection_keys.add((sha, reason))
    _log(batch, spath, sha, "refused", reason, machines=machines, warnings=warnings)
    return FileOutcome(spath, "refused", reason, machines=tuple(machines), sha256=sha,
                       warnings=tuple(warnings))


def _conflict_reason(path: Path, conflicts: list[tuple[PreparedRun, _Known]]) -> str:
    run, known = conflicts[0]
    when = known.ingested_at.astimezone(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    more = f" (and {len(conflicts) - 1} more run(s))" if len(conflicts) > 1 else ""
    return (f"{path}: run {run.machine_id}/{run.run_id} already ingested from "
            f"{known.source_path} on {when} with different content; re-ingest under a new "
            f"run_id{more}")


@dataclass
class _Loaded:
    """Stage 1 result for one file (computed in a worker thread; touches no shared state)."""

    path: Path
    sha: str | None = None
    refusal: tuple[str, str, Exception | None] | None = None  # (reason, kind, error)
    runs: list[PreparedRun] | None = None  # None: not read (fast path or refused)
    warnings: tuple[str, ...] = ()
    no_file: bool = False  # missing/unreadable: nothing to keep in rejected/


def _load(path: Path, good_shas: dict[str, tuple[str, ...]]) -> _Loaded:
    """Hash, read, validate and canonicalise one file (no catalog access)."""
    spath = str(path)
    if not path.exists():
        return _Loaded(path, refusal=(f"{spath}: no such file or directory", "io", None),
                       no_file=True)
    try:
        sha = file_sha256(path)
    except OSError as exc:
        return _Loaded(path, refusal=(f"{spath}: cannot read file: {exc.strerror or exc}", "io",
                                      exc), no_file=True)
    if not _has_v1_suffix(path.name):
        return _Loaded(path, sha, refusal=(
            f"{spath}: unsupported file type {path.suffix or '(none)'!r}; format v1 files are "
            f"{', '.join(SUFFIXES)}", "format", None))
    if sha in good_shas:  # fast path; the decision stage re-checks against current state
        return _Loaded(path, sha)
    try:
        result = schemas.read_v1(path)
    except schemas.FormatError as exc:
        return _Loaded(path, sha, refusal=(str(exc), "format", exc))
    except (pa.ArrowException, OSError, UnicodeDecodeError) as exc:
        return _Loaded(path, sha, refusal=(f"{spath}: unreadable: {exc}", "format", exc))
    warnings = tuple(result.warnings)
    runs = prepare_runs(result.table)
    if not runs:
        return _Loaded(path, sha, refusal=(f"{spath}: no data rows", "format", None),
                       warnings=warnings)
    return _Loaded(path, sha, runs=runs, warnings=warnings)


def _submit_write(writers: ThreadPoolExecutor, slots: threading.BoundedSemaphore, final: Path,
                  runs: Sequence[PreparedRun]) -> Future:
    """Queue a run write; blocks while ``MAX_PENDING_WRITES`` are queued (memory bound: each
    queued write holds its run's table)."""
    slots.acquire()
    try:
        fut = writers.submit(_write_run_parquet, final, runs)
    except BaseException:
        slots.release()
        raise
    fut.add_done_callback(lambda _f: slots.release())
    return fut


def _decide(layout: Layout, state: _State, batch: _Batch, loaded: _Loaded,
            writers: ThreadPoolExecutor) -> FileOutcome:
    """Stage 2 (sequential, input order): compare with the catalog, write new runs."""
    path, sha, spath = loaded.path, loaded.sha, str(loaded.path)
    warnings = loaded.warnings
    if loaded.refusal is not None:
        reason, kind, err = loaded.refusal
        if loaded.no_file:
            _log(batch, spath, sha, "refused", reason)
            return FileOutcome(spath, "refused", reason, sha256=sha)
        return _refuse(layout, state, batch, path, sha, reason, kind, err, warnings)
    if loaded.runs is None:
        if sha in state.good_shas:
            machines = state.good_shas[sha]
            _log(batch, spath, sha, "unchanged", machines=machines)
            return FileOutcome(spath, "unchanged", machines=machines, sha256=sha)
        # Not reachable with the current flow (good_shas only grows), but never guess.
        loaded = _load(path, {})
        return _decide(layout, state, batch, loaded, writers)
    runs = loaded.runs
    new: list[PreparedRun] = []
    conflicts: list[tuple[PreparedRun, _Known]] = []
    for run in runs:
        known = state.runs.get((run.machine_id, run.run_id))
        if known is None:
            new.append(run)
        elif known.content_hash != run.content_hash:
            conflicts.append((run, known))
    machines = tuple(sorted({r.machine_id for r in runs}))
    if conflicts:
        return _refuse(layout, state, batch, path, sha, _conflict_reason(path, conflicts),
                       "conflict", warnings=warnings, machines=machines)
    if not new:
        state.good_shas.setdefault(sha, machines)
        _log(batch, spath, sha, "unchanged", machines=machines, warnings=warnings)
        return FileOutcome(spath, "unchanged", machines=machines, sha256=sha, warnings=warnings)
    now = _now()
    by_machine: dict[str, list[PreparedRun]] = {}
    for run in new:  # canonical order: grouped by machine, run_id ascending
        by_machine.setdefault(run.machine_id, []).append(run)
    for machine_id, seg in by_machine.items():
        rel = layout.run_file_rel(machine_id, seg[0].run_id, segment_hash(seg), len(seg) - 1)
        final = layout.abs(rel)
        if final.parent not in state.dirs:
            final.parent.mkdir(parents=True, exist_ok=True)
            state.dirs.add(final.parent)
        batch.writes.append(_submit_write(writers, state.write_slots, final, seg))
        batch.files_written.append(final)
        for run in seg:
            batch.runs.append(dict(
                machine_id=run.machine_id, run_id=run.run_id, content_hash=run.content_hash,
                file_rel=rel, n_points=run.n_points, n_forward=run.n_forward,
                n_reverse=run.n_reverse, test=run.test, axis=run.axis,
                direction=run.direction, condition=run.condition, instrument=run.instrument,
                first_at=run.first_at, last_at=run.last_at,
                temperature_min_c=run.temperature_min_c,
                temperature_max_c=run.temperature_max_c, source_path=spath, source_sha256=sha,
                ingested_at=now))
            state.runs[(run.machine_id, run.run_id)] = _Known(run.content_hash, spath, now)
    n_points = sum(r.n_points for r in new)
    state.good_shas.setdefault(sha, machines)
    _log(batch, spath, sha, "landed", n_runs=len(new), n_points=n_points, machines=machines,
         warnings=warnings)
    return FileOutcome(spath, "landed", None, len(new), n_points, machines, sha, warnings)


def ingest(layout: Layout, paths: Iterable[str | os.PathLike[str]], *,
           timeout_s: float = db.DEFAULT_TIMEOUT_S) -> IngestReport:
    """Ingest files/folders into the warehouse at ``layout`` (see module docstring)."""
    items = expand_paths(paths, layout)
    report = IngestReport()
    with db.writer_lock(layout, timeout_s):
        with db.connect(layout, timeout_s=timeout_s) as con:
            recover(layout, con)
            state = _State.load(con)
        batch = _Batch()
        last_commit_s = 0.0
        with ThreadPoolExecutor(READ_WORKERS, thread_name_prefix="truerail-read") as readers, \
                ThreadPoolExecutor(WRITE_WORKERS, thread_name_prefix="truerail-write") as writers:
            pending: deque[Future] = deque()
            todo = iter(items)
            while True:
                # keep READ_AHEAD files loading ahead of the sequential decision stage
                while len(pending) < READ_AHEAD:
                    item = next(todo, None)
                    if item is None:
                        break
                    pending.append(readers.submit(_load, item[0], state.good_shas))
                if not pending:
                    break
                report.files.append(_decide(layout, state, batch, pending.popleft().result(),
                                            writers))
                if batch.due(last_commit_s):
                    last_commit_s = _commit(layout, batch)
                    batch = _Batch()
            _commit(layout, batch)
    return report
