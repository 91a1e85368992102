"""DuckDB access for the warehouse: short connections, one writer at a time, idempotent schema.

DuckDB allows ONE read-write process per database file (readers in other processes are refused
while it is open, and vice versa).  The warehouse therefore keeps only small tables (run catalog,
ingest log, rejections, model versions) and views in ``warehouse.duckdb``; the points themselves are
Parquet files (``layout.py``).  Access rules:

* every access is a *short* connection: ``with connect(home) as con: ...`` opens, yields, closes;
* writer processes serialise on an ``fcntl`` lock (``home/.writer.lock``), re-entrant within a
  process, so that a multi-step write (Parquet files, then catalog) is never interleaved with
  another writer;
* opening retries with exponential backoff while DuckDB reports a lock conflict (e.g. a Dagster run
  in another process holds the file), up to ``timeout_s``; then ``WarehouseBusy``;
* every write-open creates/migrates the schema idempotently (``CREATE TABLE IF NOT EXISTS``,
  ``CREATE OR REPLACE VIEW``) and re-creates the views with the *current* absolute home, so a moved
  home heals on its next write-open; read-only DuckDB clients opened from outside see the views.

Only DuckDB's built-in Parquet/JSON support is used (extensions cannot be downloaded).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import random
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import duckdb
import pyarrow as pa

from .layout import Layout

#: Version of the DuckDB table layout below; bump together with a migration step in
#: ``ensure_schema``.
SCHEMA_VERSION = 4  # 2: component_history view; 3: recalibration view; 4: per-component dates

#: Recalibration scheduling (view ``recalibration``). A machine is due again when the drift of one
#: of its components, extrapolated from that component's last measurement, reaches this change of
#: straightness, µm: a few times a laser straightness measurement's noise (0.5-1 µm), i.e. the
#: smallest change a new campaign can confirm.
RECALIBRATION_TOLERANCE_UM = 5.0
#: ... and at the latest this long after the component's last measurement, days (ISO 230-1 leaves the interval to
#: the user; yearly re-verification is the common practice).
RECALIBRATION_MAX_INTERVAL_DAYS = 365
#: A component's change between two versions counts as drift only beyond this many times the
#: model's noise estimate: smaller changes are within what refitting new noisy data gives.
DRIFT_SIGNIFICANCE_NOISE = 2.0

#: Default time (s) to wait for the writer lock or for DuckDB's file lock.  A Dagster run or a
#: large ingest can legitimately hold the file for tens of seconds; two minutes is long enough for
#: that and short enough that a stuck process is reported rather than waited on forever.
DEFAULT_TIMEOUT_S = 120.0
#: First retry delay (s) and its cap; delays double (with +-25 % jitter so that competing processes
#: do not retry in lock-step).
_BACKOFF_START_S = 0.01
_BACKOFF_CAP_S = 1.0

#: Substrings of DuckDB error messages that mean "someone else holds the file right now".
_LOCK_CONFLICT_MARKERS = (
    "could not set lock",
    "conflicting lock",
    "different configuration",  # same process, other connection mode still open (another thread)
    "resource temporarily unavailable",
)


class WarehouseBusy(TimeoutError):
    """The warehouse stayed locked by another process for longer than the timeout."""


# --------------------------------------------------------------------------------------------
# fcntl writer lock (re-entrant within a process)
# --------------------------------------------------------------------------------------------
class _ProcessLock:
    """One lock file, held by at most one thread of this process (depth-counted re-entrancy)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rlock = threading.RLock()
        self.fd: int | None = None
        self.depth = 0


_LOCKS: dict[str, _ProcessLock] = {}
_LOCKS_GUARD = threading.Lock()


def _backoff(deadline: float, delay: float) -> float:
    """Sleep ``delay`` (+-25 % jitter, never past ``deadline``) and return the next delay."""
    remaining = deadline - time.monotonic()
    time.sleep(max(0.0, min(remaining, delay * random.uniform(0.75, 1.25))))
    return min(delay * 2.0, _BACKOFF_CAP_S)


@contextlib.contextmanager
def writer_lock(layout: Layout, timeout_s: float = DEFAULT_TIMEOUT_S) -> Iterator[None]:
    """Hold the home's writer lock (exclusive across processes, re-entrant in this thread).

    Raises ``WarehouseBusy`` when another process keeps it for more than ``timeout_s``.
    """
    layout.home.mkdir(parents=True, exist_ok=True)
    key = str(layout.lock_path)
    with _LOCKS_GUARD:
        lock = _LOCKS.setdefault(key, _ProcessLock(layout.lock_path))
    if not lock.rlock.acquire(timeout=timeout_s):
        raise WarehouseBusy(f"{layout.home}: writer lock held by another thread for > {timeout_s:g} s")
    try:
        if lock.depth == 0:
            fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o644)
            deadline = time.monotonic() + timeout_s
            delay = _BACKOFF_START_S
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except OSError as exc:
                    if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                        os.close(fd)
                        raise
                    if time.monotonic() >= deadline:
                        os.close(fd)
                        raise WarehouseBusy(
                            f"{layout.home}: warehouse is being written by another process "
                            f"(lock {key} held for > {timeout_s:g} s)") from exc
                    delay = _backoff(deadline, delay)
            lock.fd = fd
        lock.depth += 1
    except BaseException:
        lock.rlock.release()
        raise
    try:
        yield
    finally:
        lock.depth -= 1
        if lock.depth == 0 and lock.fd is not None:
            fcntl.flock(lock.fd, fcntl.LOCK_UN)
            os.close(lock.fd)
            lock.fd = None
        lock.rlock.release()


# --------------------------------------------------------------------------------------------
# connections
# --------------------------------------------------------------------------------------------
def _is_lock_conflict(exc: BaseException) -> bool:
    msg = str(exc).lower()
    return any(m in msg for m in _LOCK_CONFLICT_MARKERS)


def _open(path: Path, read_only: bool, timeout_s: float) -> duckdb.DuckDBPyConnection:
    deadline = time.monotonic() + timeout_s
    delay = _BACKOFF_START_S
    while True:
        try:
            con = duckdb.connect(str(path), read_only=read_only)
            break
        except (duckdb.IOException, duckdb.ConnectionException) as exc:
            if not _is_lock_conflict(exc):
                raise
            if time.monotonic() >= deadline:
                raise WarehouseBusy(
                    f"{path}: DuckDB file is locked by another process for > {timeout_s:g} s "
                    f"({exc})") from exc
            delay = _backoff(deadline, delay)
    # Timestamps are reported in UTC whatever the client's locale (v1 stores UTC instants).
    con.execute("SET TimeZone = 'UTC'")
    return con


@contextlib.contextmanager
def connect(home: Layout | str | os.PathLike[str] | None = None, read_only: bool = False, *,
            timeout_s: float = DEFAULT_TIMEOUT_S, _views_later: bool = False
            ) -> Iterator[duckdb.DuckDBPyConnection]:
    """Open a short DuckDB connection to the home's ``warehouse.duckdb``; close it on exit.

    ``read_only=False`` (writer): holds the writer lock for the duration, and creates/migrates the
    schema and re-creates the views (absolute paths of *this* home) before yielding.
    ``read_only=True``: no writer lock; initialises the warehouse first if it does not exist yet.
    Both retry on DuckDB lock conflicts with backoff (``WarehouseBusy`` after ``timeout_s``).
    ``_views_later`` (internal): the caller re-creates the views itself, inside its own
    transaction, before closing (the ingest commit does, so as not to build them twice).
    """
    layout = home if isinstance(home, Layout) else Layout.resolve(home)
    if read_only:
        if not layout.db_path.exists():
            with connect(layout, read_only=False, timeout_s=timeout_s):
                pass
        con = _open(layout.db_path, True, timeout_s)
        try:
            yield con
        finally:
            con.close()
        return
    with writer_lock(layout, timeout_s):
        layout.ensure_dirs()
        con = _open(layout.db_path, False, timeout_s)
        try:
            ensure_schema(con, layout, views=not _views_later)
            yield con
        finally:
            con.close()


@contextlib.contextmanager
def transaction(con: duckdb.DuckDBPyConnection) -> Iterator[duckdb.DuckDBPyConnection]:
    """``BEGIN`` ... ``COMMIT`` (``ROLLBACK`` and re-raise on any exception)."""
    con.execute("BEGIN TRANSACTION")
    try:
        yield con
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")


# --------------------------------------------------------------------------------------------
# schema
# --------------------------------------------------------------------------------------------
_TABLES = """
CREATE TABLE IF NOT EXISTS meta (
    key VARCHAR PRIMARY KEY,
    value VARCHAR
);
CREATE TABLE IF NOT EXISTS catalog_runs (
    machine_id VARCHAR NOT NULL,
    run_id VARCHAR NOT NULL,
    content_hash VARCHAR NOT NULL,
    file_rel VARCHAR NOT NULL,
    n_points BIGINT NOT NULL,
    n_forward BIGINT NOT NULL,
    n_reverse BIGINT NOT NULL,
    test VARCHAR,
    axis VARCHAR,
    direction VARCHAR,
    condition VARCHAR,
    instrument VARCHAR,
    first_at TIMESTAMPTZ,
    last_at TIMESTAMPTZ,
    temperature_min_c DOUBLE,
    temperature_max_c DOUBLE,
    source_path VARCHAR,
    source_sha256 VARCHAR,
    ingested_at TIMESTAMPTZ NOT NULL,
    PRIMARY KEY (machine_id, run_id)
);
CREATE TABLE IF NOT EXISTS log_ingest (
    path VARCHAR NOT NULL,
    sha256 VARCHAR,
    status VARCHAR NOT NULL,
    reason VARCHAR,
    n_runs_new BIGINT NOT NULL,
    n_points_new BIGINT NOT NULL,
    machines VARCHAR[],
    n_warnings BIGINT NOT NULL,
    warnings VARCHAR[],
    "at" TIMESTAMPTZ NOT NULL
);
CREATE TABLE IF NOT EXISTS log_rejections (
    path VARCHAR NOT NULL,
    reason VARCHAR NOT NULL,
    rejected_at TIMESTAMPTZ NOT NULL,
    sha256 VARCHAR NOT NULL,
    stored_rel VARCHAR NOT NULL,
    kind VARCHAR NOT NULL,
    error_row BIGINT,
    error_column VARCHAR,
    error_value VARCHAR,
    error_rule VARCHAR
);
CREATE TABLE IF NOT EXISTS catalog_models (
    machine_id VARCHAR NOT NULL,
    version INTEGER NOT NULL,
    method VARCHAR NOT NULL,
    created_at TIMESTAMPTZ NOT NULL,
    n_runs BIGINT NOT NULL,
    noise_um DOUBLE,
    content_hash VARCHAR NOT NULL,
    parent_version INTEGER,
    stats JSON,
    effects JSON,
    run_ids JSON,
    artifact_rel VARCHAR NOT NULL,
    PRIMARY KEY (machine_id, version)
);
"""


def _sql_str(value: str) -> str:
    """A SQL string literal."""
    return "'" + str(value).replace("'", "''") + "'"


def _duck_type(t: pa.DataType) -> str:
    """DuckDB type of an Arrow type (the subset used by format v1)."""
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return "VARCHAR"
    if pa.types.is_floating(t):
        return "DOUBLE"
    if pa.types.is_integer(t):
        return "BIGINT"
    if pa.types.is_boolean(t):
        return "BOOLEAN"
    if pa.types.is_timestamp(t):
        return "TIMESTAMPTZ" if t.tz is not None else "TIMESTAMP"
    if pa.types.is_date(t):
        return "DATE"
    raise TypeError(f"no DuckDB type for Arrow type {t}")


def point_schema() -> pa.Schema:
    """``schemas.v1.POINT_SCHEMA`` (imported lazily: ``schemas`` is another package)."""
    import schemas.v1

    return schemas.v1.POINT_SCHEMA


def ensure_schema(con: duckdb.DuckDBPyConnection, layout: Layout, views: bool = True) -> None:
    """Create/migrate tables and re-create every view for this home (idempotent, transactional)."""
    with transaction(con):
        con.execute(_TABLES)
        con.execute("INSERT OR REPLACE INTO meta VALUES ('schema_version', ?), ('home', ?)",
                    [str(SCHEMA_VERSION), str(layout.home)])
        if views:
            refresh_views(con, layout)


def refresh_views(con: duckdb.DuckDBPyConnection, layout: Layout) -> None:
    """(Re-)create the SQL views of contracts §4 (plus extras) with absolute paths of ``layout``.

    The ``points`` view reads exactly the Parquet files referenced by the committed run catalog,
    so files written by an ingest that never committed are invisible.  Call inside the transaction
    that changes ``catalog_runs`` so that catalog and view change atomically.
    """
    home = _sql_str(str(layout.home) + "/")
    fields = point_schema()
    cols = [f.name for f in fields]
    files = [r[0] for r in con.execute(
        "SELECT file_rel FROM catalog_runs GROUP BY machine_id, file_rel "
        "ORDER BY machine_id, min(first_at), file_rel").fetchall()]
    if files:
        prefix = str(layout.home).replace("'", "''") + "/"
        listing = ", ".join("'" + prefix + rel.replace("'", "''") + "'" for rel in files)
        select = ", ".join(f"p.{c}" for c in cols)
        points_sql = (
            f"SELECT {select}, c.ingested_at FROM read_parquet([{listing}], "
            f"hive_partitioning = false, union_by_name = false) AS p "
            f"JOIN catalog_runs AS c ON c.machine_id = p.machine_id AND c.run_id = p.run_id")
    else:
        typed = ", ".join(f"CAST(NULL AS {_duck_type(f.type)}) AS {f.name}" for f in fields)
        points_sql = f"SELECT {typed}, CAST(NULL AS TIMESTAMPTZ) AS ingested_at WHERE false"
    con.execute(f"CREATE OR REPLACE VIEW points AS {points_sql}")
    con.execute(f"""
        CREATE OR REPLACE VIEW runs AS
        SELECT machine_id, run_id, test, axis, direction, n_points, first_at, last_at, ingested_at,
               source_path, source_sha256, content_hash, n_forward, n_reverse,
               temperature_min_c, temperature_max_c, condition, instrument,
               {home} || file_rel AS file_path
        FROM catalog_runs""")
    con.execute("""
        CREATE OR REPLACE VIEW machines AS
        SELECT machine_id, count(*) AS n_runs, sum(n_points)::BIGINT AS n_points,
               min(first_at) AS first_at, max(last_at) AS last_at,
               max(ingested_at) AS last_ingested_at
        FROM catalog_runs GROUP BY machine_id""")
    con.execute("""
        CREATE OR REPLACE VIEW ingest_log AS
        SELECT path, sha256, status, reason, n_runs_new, n_points_new, machines, n_warnings,
               warnings, "at", "at" AS attempted_at
        FROM log_ingest""")
    con.execute(f"""
        CREATE OR REPLACE VIEW rejections AS
        SELECT path, reason, rejected_at, sha256, {home} || stored_rel AS stored_path,
               {home} || stored_rel || '.reason.txt' AS reason_path, kind,
               error_row, error_column, error_value, error_rule
        FROM log_rejections""")
    con.execute(f"""
        CREATE OR REPLACE VIEW model_versions AS
        SELECT machine_id, version, method, created_at, n_runs, noise_um, content_hash,
               parent_version, stats, effects, run_ids, {home} || artifact_rel AS artifact_path
        FROM catalog_models""")
    # Drift: each component's straightness per registered version, its change since the
    # machine's previous version and the rate of change between the campaigns they were fitted
    # on (when the version records its campaign; see fitting.campaigns).
    con.execute("""
        CREATE OR REPLACE VIEW component_history AS
        WITH keyed AS (
            SELECT machine_id, version, created_at, method, noise_um, stats,
                   unnest(json_keys(stats)) AS stat
            FROM catalog_models),
        comp AS (
            SELECT machine_id, version, created_at, method, noise_um,
                   split_part(stat, '.', 1) AS component,
                   CAST(stats ->> ('$."' || stat || '"') AS DOUBLE) AS straightness_um,
                   -- the component's own last run (components may come from different campaigns),
                   -- else the version's campaign
                   to_timestamp(coalesce(
                       CAST(stats ->> ('$."' || split_part(stat, '.', 1) || '.measured_until_us"') AS DOUBLE),
                       CAST(stats ->> '$.campaign_last_at_us' AS DOUBLE)) / 1e6) AS measured_until
            FROM keyed WHERE stat LIKE '%.straightness_um')
        SELECT machine_id, version, created_at, measured_until, method, component,
               straightness_um, noise_um,
               straightness_um - lag(straightness_um) OVER w AS change_um,
               (straightness_um - lag(straightness_um) OVER w)
                   / nullif(date_diff('second', lag(measured_until) OVER w, measured_until), 0)
                   * 86400 * 365.25 AS change_um_per_year
        FROM comp
        WINDOW w AS (PARTITION BY machine_id, component ORDER BY version)""")
    # Fleet recalibration schedule: per machine, its last campaign, its fastest significant drift
    # and the date when the first component is due: its own last measurement plus the time its
    # drift takes to reach the tolerance (or the maximum interval, if sooner). Per component, so
    # that a re-check of one axis does not move the others' dates.
    con.execute(f"""
        CREATE OR REPLACE VIEW recalibration AS
        WITH latest AS (
            SELECT * FROM component_history
            QUALIFY row_number() OVER (PARTITION BY machine_id, component ORDER BY version DESC) = 1),
        drift AS (
            SELECT machine_id, component, measured_until,
                   CASE WHEN abs(change_um) > {DRIFT_SIGNIFICANCE_NOISE} * noise_um
                        THEN abs(change_um_per_year) ELSE 0 END AS drift_um_per_year
            FROM latest),
        due AS (
            SELECT *, measured_until + to_days(CAST(least({RECALIBRATION_MAX_INTERVAL_DAYS},
                       CASE WHEN drift_um_per_year > 0
                            THEN floor({RECALIBRATION_TOLERANCE_UM} / drift_um_per_year * 365.25)
                            ELSE {RECALIBRATION_MAX_INTERVAL_DAYS} END) AS INTEGER)) AS due_at
            FROM drift)
        SELECT machine_id, max(measured_until) AS last_campaign_at,
               arg_max(component, drift_um_per_year) FILTER (WHERE drift_um_per_year > 0) AS fastest_component,
               max(drift_um_per_year) AS drift_um_per_year,
               arg_min(component, due_at) AS due_component,
               arg_min(drift_um_per_year, due_at) AS due_component_drift_um_per_year, min(due_at) AS due_at
        FROM due GROUP BY machine_id""")


def current_home_ok(layout: Layout, timeout_s: float = DEFAULT_TIMEOUT_S) -> bool:
    """True when the DuckDB file exists and its views were last written for this home/schema."""
    if not layout.db_path.exists():
        return False
    try:
        with connect(layout, read_only=True, timeout_s=timeout_s) as con:
            rows = dict(con.execute("SELECT key, value FROM meta").fetchall())
    except duckdb.CatalogException:
        return False
    return rows.get("home") == str(layout.home) and rows.get("schema_version") == str(SCHEMA_VERSION)
