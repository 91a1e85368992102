"""Read interchange-format v1 files (CSV or Parquet) into ``POINT_SCHEMA`` tables.

CSV: UTF-8 (a BOM is tolerated), comma-separated, one header row, optionally compressed
(``.csv.gz`` etc., detected from the extension). Empty cells are null; nothing else is (``NA``,
``nan`` are not null markers: ``nan`` is read as NaN and refused by rule ``finite``).

Parquet: the same columns. Written by other tools, so these are accepted and normalised:
text as string / large_string / string_view / dictionary; numbers as any float, integer or
decimal; ``measured_at`` as a tz-aware timestamp of any unit and zone, or as ISO 8601 text with an
offset. Naive timestamps (no zone) are refused (rule ``timestamp_offset``).

Columns beyond v1 are **dropped** with a warning naming them (rule ``extra_columns``): the
warehouse stores exactly ``POINT_SCHEMA`` so that files from every tool concatenate.

Fast path: one multithreaded pyarrow CSV read with the final column types, then vectorised
validation (:mod:`schemas.rules`). Only when that read fails is the file re-read with every
column as text, to find the first offending cell by bisection and, for CSV, its physical line.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from . import v1
from .coerce import coerce_table
from .errors import FormatError
from .rules import check_table

__all__ = ["ReadResult", "read_v1", "read_raw", "CSV_SUFFIXES", "PARQUET_SUFFIXES"]

CSV_SUFFIXES = (".csv", ".csv.gz", ".csv.bz2", ".csv.zst", ".csv.lz4")
PARQUET_SUFFIXES = (".parquet", ".pq", ".parq")
_PARQUET_MAGIC = b"PAR1"
#: Bytes read to find the header line (a v1 header is ~150 bytes; 64 KiB leaves room for many extra columns).
_HEADER_PROBE_BYTES = 1 << 16

#: Types used for the fast CSV read. Timestamps parse at ns (up to nine fractional digits) and
#: are truncated to µs by ``coerce_table``.
_CSV_FAST_TYPES: dict[str, pa.DataType] = {
    **{c: pa.string() for c in v1.STRING_COLUMNS},
    **{c: pa.float64() for c in v1.FLOAT_COLUMNS},
    "measured_at": pa.timestamp("ns", tz="UTC"),
}


@dataclass(frozen=True)
class ReadResult:
    """A v1 file that passed every rule.

    Attributes
    ----------
    table : pa.Table
        Exactly ``schemas.v1.POINT_SCHEMA``; ``measured_at`` in UTC, ``condition`` filled.
    warnings : list of str
        Accepted-but-noteworthy findings, each ending in ``[rule <id>]``.
    path : str
        The file as given.
    """

    table: pa.Table
    warnings: list[str] = field(default_factory=list)
    path: str = ""


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith(PARQUET_SUFFIXES):
        return "parquet"
    if name.endswith(CSV_SUFFIXES):
        return "csv"
    with open(path, "rb") as fh:
        head = fh.read(4)
    return "parquet" if head == _PARQUET_MAGIC else "csv"


def read_v1(path: str | os.PathLike) -> ReadResult:
    """Read and validate one v1 file.

    Parameters
    ----------
    path : str or PathLike
        A ``.csv`` (optionally compressed) or ``.parquet`` file; other names are sniffed
        (Parquet magic bytes, else CSV).

    Returns
    -------
    ReadResult
        ``table`` with ``POINT_SCHEMA``, ``warnings``, ``path``.

    Raises
    ------
    FormatError
        The first broken rule, naming file, row (1-based data row), column, value and rule;
        for CSV also the physical line.
    FileNotFoundError, IsADirectoryError
        When ``path`` does not exist or is not a file.
    """
    p = Path(path)
    label = str(path)
    if not p.exists():
        raise FileNotFoundError(f"{label}: no such file")
    if not p.is_file():
        raise IsADirectoryError(f"{label}: not a file (read_v1 reads one file)")
    warnings: list[str] = []
    kind = _kind(p)
    try:
        raw = _read_csv(p, label) if kind == "csv" else _read_parquet(p, label)
        table = coerce_table(raw, label, warnings)
        warnings.extend(check_table(table, label))
    except FormatError as err:
        if kind == "csv" and err.row is not None and err.line is None:
            raise err.with_line(_csv_line_of_row(p, err.row)) from None
        raise
    return ReadResult(table=table, warnings=warnings, path=label)


def read_raw(path: str | os.PathLike) -> pa.Table:
    """The file's columns as read, before coercion and rules (for tools and tests)."""
    p = Path(path)
    return _read_csv(p, str(path)) if _kind(p) == "csv" else _read_parquet(p, str(path))


# --------------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------------


def _csv_header(path: Path, label: str) -> list[str]:
    with pa.input_stream(str(path), compression="detect") as fh:
        probe = fh.read(_HEADER_PROBE_BYTES)
    if not probe.strip():
        raise FormatError(label, None, None, "the file is empty (no header, no rows)", None,
                          rule="empty_file")
    first = probe.split(b"\n", 1)[0]
    try:
        text = first.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FormatError(label, None, None, f"header is not UTF-8 ({exc.reason})",
                          first[:80].decode("latin-1"), rule="csv_syntax") from None
    header = next(csv.reader([text.rstrip("\r")]), [])
    if not header or all(not h.strip() for h in header):
        raise FormatError(label, None, None, "the first line is not a header", text[:80],
                          rule="empty_file")
    return header


def _read_csv(path: Path, label: str) -> pa.Table:
    header = _csv_header(path, label)
    types = {c: _CSV_FAST_TYPES[c] for c in header if c in _CSV_FAST_TYPES}
    # Columns outside v1 are read as text (never type-inferred, so they cannot fail the read).
    types.update({c: pa.string() for c in header if c not in _CSV_FAST_TYPES})
    read_opts = pacsv.ReadOptions(use_threads=True)
    parse_opts = pacsv.ParseOptions(delimiter=",", newlines_in_values=False)
    conv = pacsv.ConvertOptions(
        column_types=types, null_values=[""], strings_can_be_null=True,
        quoted_strings_can_be_null=True, true_values=[], false_values=[],
    )
    try:
        return pacsv.read_csv(str(path), read_options=read_opts, parse_options=parse_opts,
                              convert_options=conv)
    except pa.ArrowInvalid:
        return _read_csv_as_text(path, label, header)


def _read_csv_as_text(path: Path, label: str, header: list[str]) -> pa.Table:
    """Error path: every column as text, so ``coerce_table`` can pinpoint the bad cell."""
    conv = pacsv.ConvertOptions(
        column_types={c: pa.string() for c in header}, null_values=[""],
        strings_can_be_null=True, quoted_strings_can_be_null=True,
    )
    try:
        raw = pacsv.read_csv(str(path), parse_options=pacsv.ParseOptions(newlines_in_values=True),
                             convert_options=conv)
    except pa.ArrowInvalid as err:
        raise _csv_syntax_error(path, label, header, err) from None
    # The text read succeeded (e.g. quoted line breaks, which the fast read does not allow), so
    # the caller's coerce_table parses these columns and pinpoints any bad cell.
    return raw


def _csv_syntax_error(path: Path, label: str, header: list[str], err: Exception) -> FormatError:
    """Locate a row with the wrong field count or invalid UTF-8 (Python scan, error path only)."""
    with pa.input_stream(str(path), compression="detect") as fh:
        data = fh.read()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        lo = data.rfind(b"\n", 0, exc.start) + 1
        hi = data.find(b"\n", exc.start)
        snippet = data[lo: hi if hi >= 0 else len(data)].decode("utf-8", "replace")
        fields = next(csv.reader([snippet.rstrip("\r")]), [])
        bad = [j for j, f in enumerate(fields) if "\ufffd" in f]
        column = header[bad[0]] if bad and bad[0] < len(header) else None
        if column is not None:
            snippet = fields[bad[0]]
        return FormatError(label, line - 1 if line > 1 else None, column,
                           f"invalid UTF-8 at byte {exc.start} ({exc.reason}); v1 CSV is UTF-8",
                           snippet, rule="csv_syntax", line=line)
    reader = csv.reader(io.StringIO(text, newline=""))
    next(reader, None)
    row = 0
    start_line = 2
    for fields in reader:
        if not fields:
            start_line = reader.line_num + 1
            continue
        row += 1
        if len(fields) != len(header):
            return FormatError(
                label, row, None,
                f"{len(fields)} fields where the header has {len(header)}",
                ",".join(fields)[:200], rule="csv_syntax", line=start_line,
            )
        start_line = reader.line_num + 1
    return FormatError(label, None, None, f"unreadable CSV: {err}", None, rule="csv_syntax")


def _csv_line_of_row(path: Path, row: int) -> int | None:
    """Physical line (1-based) where data row ``row`` starts: skips blank lines, follows quotes."""
    try:
        with pa.input_stream(str(path), compression="detect") as fh:
            text = fh.read().decode("utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None
    reader = csv.reader(io.StringIO(text, newline=""))
    next(reader, None)
    seen = 0
    start_line = reader.line_num + 1
    for fields in reader:
        if fields:
            seen += 1
            if seen == row:
                return start_line
        start_line = reader.line_num + 1
    return None


# --------------------------------------------------------------------------------------------------
# Parquet
# --------------------------------------------------------------------------------------------------


def _read_parquet(path: Path, label: str) -> pa.Table:
    try:
        pf = pq.ParquetFile(str(path))
    except (pa.ArrowInvalid, OSError) as exc:
        raise FormatError(label, None, None, f"not a readable Parquet file ({exc})", None,
                          rule="file_format") from None
    names = pf.schema_arrow.names
    wanted = [c for c in names if c in v1.COLUMNS]
    extra = [c for c in names if c not in v1.COLUMNS]
    if pf.metadata.num_rows == 0 and not names:
        raise FormatError(label, None, None, "the file has no columns", None, rule="empty_file")
    try:
        t = pf.read(columns=wanted) if len(set(names)) == len(names) else pf.read()
    except (pa.ArrowInvalid, OSError) as exc:
        raise FormatError(label, None, None, f"unreadable Parquet data ({exc})", None,
                          rule="file_format") from None
    if extra and len(set(names)) == len(names):
        # keep the names so coerce_table can warn about them, without reading their data
        for c in extra:
            t = t.append_column(pa.field(c, pa.null()), pa.nulls(t.num_rows))
    return t
