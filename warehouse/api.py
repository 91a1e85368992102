"""``Warehouse``: the one object the rest of Truerail uses to reach stored data."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

from . import db, ingest as _ingest, registry
from .layout import Layout, check_id

#: Statement types ``Warehouse.sql`` runs.  ``SHOW``, ``DESCRIBE``, ``SUMMARIZE``, ``FROM x`` and
#: ``WITH`` queries parse as SELECT.  PRAGMA is excluded because some pragmas write files
#: (profiling output); COPY/EXPORT/ATTACH/INSTALL/LOAD/SET and every DDL/DML are refused.
READ_STATEMENT_TYPES = ("SELECT", "EXPLAIN")


class ReadOnlySQLError(ValueError):
    """``Warehouse.sql`` was given a statement that is not a read-only query."""


class UnknownMachineError(LookupError):
    """No run of that machine is in the warehouse."""


class Warehouse:
    """Warehouse and model registry under one home (contracts §3, DESIGN.md "Storage layout").

    Parameters
    ----------
    home : str or path-like, optional
        Explicit home; else ``$TRUERAIL_HOME``; else ``./.truerail``.  Created if missing.
    timeout_s : float
        How long to wait for another process's lock before ``db.WarehouseBusy``.

    Opening initialises a new home, and when the DuckDB file was last written for another path
    (the home was moved or copied) or an older schema, re-creates the views (a write-open, which
    also runs ``recover()``).  Otherwise opening only reads.
    """

    def __init__(self, home: str | os.PathLike[str] | None = None, *,
                 timeout_s: float = db.DEFAULT_TIMEOUT_S) -> None:
        self.layout = Layout.resolve(home)
        self.timeout_s = float(timeout_s)
        if not db.current_home_ok(self.layout, self.timeout_s):
            self.recover()

    def __repr__(self) -> str:
        return f"Warehouse({str(self.home)!r})"

    @property
    def home(self):
        return self.layout.home

    @property
    def db_path(self):
        return self.layout.db_path

    # --- writing -------------------------------------------------------------------------------
    def ingest(self, paths: Iterable[str | os.PathLike[str]] | str | os.PathLike[str]
               ) -> _ingest.IngestReport:
        """Read v1 files/folders into the warehouse (idempotent; see ``warehouse.ingest``)."""
        return _ingest.ingest(self.layout, paths, timeout_s=self.timeout_s)

    def recover(self) -> list:
        """Re-create schema and views, delete files no committed row references; return them."""
        with db.connect(self.layout, timeout_s=self.timeout_s) as con:
            return _ingest.recover(self.layout, con)

    # --- reading -------------------------------------------------------------------------------
    def connect(self, read_only: bool = True):
        """A short DuckDB connection (context manager); read-only by default."""
        return db.connect(self.layout, read_only=read_only, timeout_s=self.timeout_s)

    def sql(self, query: str, params: Sequence | Mapping | None = None
            ) -> tuple[list[str], list[tuple]]:
        """Run read-only SQL over the views; return ``(column names, rows)`` of the last statement.

        Raises ``ReadOnlySQLError`` for anything but queries (checked with DuckDB's own parser
        before execution; the connection is read-only as well).
        """
        try:
            statements = duckdb.extract_statements(query)
        except duckdb.ParserException as exc:
            raise ValueError(f"SQL syntax error: {exc}") from exc
        if not statements:
            raise ValueError("empty SQL")
        for i, st in enumerate(statements, 1):
            kind = st.type.name
            if kind not in READ_STATEMENT_TYPES:
                raise ReadOnlySQLError(
                    f"warehouse SQL is read-only: statement {i} is {kind} "
                    f"({st.query.strip()[:60]!r}); only queries (SELECT, WITH, SHOW, DESCRIBE, "
                    f"SUMMARIZE, EXPLAIN) are allowed")
        with self.connect(read_only=True) as con:
            cur = None
            for j, st in enumerate(statements):
                last = j == len(statements) - 1
                cur = con.execute(st.query, params if last and params is not None else None)
            columns = [d[0] for d in cur.description] if cur.description else []
            rows = cur.fetchall() if cur.description else []
        return columns, rows

    def machines(self) -> list[str]:
        """Machine ids with at least one run, sorted."""
        with self.connect() as con:
            return [r[0] for r in con.execute(
                "SELECT DISTINCT machine_id FROM catalog_runs ORDER BY machine_id").fetchall()]

    def runs(self, machine_id: str | None = None) -> pa.Table:
        """The ``runs`` view (all machines, or one), ordered by machine, first_at, run_id."""
        sql = "SELECT * FROM runs"
        params: list = []
        if machine_id is not None:
            sql += " WHERE machine_id = ?"
            params.append(check_id("machine_id", machine_id))
        with self.connect() as con:
            return con.sql(sql + " ORDER BY machine_id, first_at, run_id",
                           params=params or None).to_arrow_table()

    def points(self, machine_id: str) -> pa.Table:
        """All committed points of one machine: POINT_SCHEMA columns + ``ingested_at``.

        Reads only that machine's Parquet files listed in the committed catalog (no fleet scan).
        Rows are grouped by run; files in order of their earliest point, runs within a file by
        run_id, points within a run in canonical (chronological) order.  Raises
        ``UnknownMachineError`` for a machine without runs.
        """
        check_id("machine_id", machine_id)
        with self.connect() as con:
            rows = con.execute(
                "SELECT file_rel, min(ingested_at) FROM catalog_runs WHERE machine_id = ? "
                "GROUP BY file_rel ORDER BY min(first_at), file_rel", [machine_id]).fetchall()
        if not rows:
            known = self.machines()
            hint = (", ".join(known[:10]) + (" ..." if len(known) > 10 else "")) or "none"
            raise UnknownMachineError(f"no runs of machine {machine_id!r} in {self.home} "
                                      f"(machines: {hint})")
        schema = db.point_schema()
        ts = pa.timestamp("us", tz="UTC")
        tables = []
        for rel, ingested_at in rows:  # one ingest wrote each file: one ingested_at per file
            t = pq.read_table(self.layout.abs(rel), schema=schema)
            tables.append(t.append_column(
                pa.field("ingested_at", ts, nullable=False),
                pa.array([ingested_at] * t.num_rows, ts)))
        return pa.concat_tables(tables).replace_schema_metadata(None)

    def verify(self, machine_id: str | None = None) -> list[str]:
        """Re-hash every committed run file; return problems (empty list: all files intact)."""
        sql = "SELECT file_rel, machine_id, run_id, content_hash FROM catalog_runs"
        params: list = []
        if machine_id is not None:
            sql += " WHERE machine_id = ?"
            params.append(machine_id)
        with self.connect() as con:
            rows = con.execute(sql, params).fetchall()
        expected: dict[str, dict] = {}
        for rel, m, r, h in rows:
            expected.setdefault(rel, {})[(m, r)] = h
        problems = []
        schema = db.point_schema()
        for rel, want in sorted(expected.items()):
            path = self.layout.abs(rel)
            try:
                t = pq.read_table(path, schema=schema)
            except (OSError, pa.ArrowException) as exc:
                problems.append(f"{path}: unreadable ({len(want)} run(s)): {exc}")
                continue
            got = _ingest.run_content_hashes(t)
            bad = sorted(f"{m}/{r}" for (m, r) in set(want) | set(got)
                         if want.get((m, r)) != got.get((m, r)))
            if bad:
                problems.append(f"{path}: run(s) {', '.join(bad)} do not match their catalog "
                                "content hash")
        return problems

    # --- model registry ------------------------------------------------------------------------
    def register_model(self, machine_id: str, method: str, model: Mapping, *,
                       run_ids: Iterable[str], noise_um: float | None, stats: Mapping,
                       parent_version: int | None = None, effects: Sequence = (),
                       n_runs: int | None = None) -> int:
        """Register an immutable model version; identical content to the latest returns it.

        See ``warehouse.registry`` for the artefact and hash definitions.
        """
        return registry.register_model(
            self.layout, machine_id, method, model, run_ids=run_ids, noise_um=noise_um,
            stats=stats, parent_version=parent_version, effects=effects, n_runs=n_runs,
            timeout_s=self.timeout_s)

    def load_model(self, machine_id: str, version: int | None = None) -> dict:
        """Artefact dict of a model version (latest by default), hash-verified."""
        return registry.load_model(self.layout, machine_id, version, timeout_s=self.timeout_s)

    def model_versions(self, machine_id: str | None = None) -> list[dict]:
        """Registered model versions (catalog rows as dicts), by machine then version."""
        return registry.model_versions(self.layout, machine_id, timeout_s=self.timeout_s)
