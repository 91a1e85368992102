"""Printing for the command line: tables, CSV, JSON and one-line refusals."""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import sys
from collections.abc import Sequence
from typing import Any


def fail(reason: str) -> None:
    """One line on standard error, prefixed with the program name."""
    line = " ".join(str(reason).split())
    print(f"truerail: {line}", file=sys.stderr)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isfinite(value) and value == int(value) and abs(value) < 1e15:
            return f"{value:.1f}"
        return f"{value:.6g}"
    if isinstance(value, _dt.datetime):
        return value.isoformat()
    return str(value)


def _jsonable(value: Any) -> Any:
    if isinstance(value, (_dt.datetime, _dt.date)):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return value


def table(columns: Sequence[str], rows: Sequence[Sequence[Any]], out=None) -> None:
    """An aligned text table (numbers right-aligned)."""
    out = out or sys.stdout
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [len(c) for c in columns]
    for row in cells:
        widths = [max(w, len(c)) for w, c in zip(widths, row)]
    numeric = [
        all(isinstance(r[i], (int, float)) and not isinstance(r[i], bool) for r in rows if r[i] is not None)
        for i in range(len(columns))
    ]

    def fmt(row):
        return "  ".join(c.rjust(w) if num else c.ljust(w) for c, w, num in zip(row, widths, numeric)).rstrip()

    print(fmt(list(columns)), file=out)
    print("  ".join("-" * w for w in widths), file=out)
    for row in cells:
        print(fmt(row), file=out)
    print(f"({len(rows)} row{'s' if len(rows) != 1 else ''})", file=out)


def csv_rows(columns: Sequence[str], rows: Sequence[Sequence[Any]], out=None) -> None:
    """Header row then the rows, comma-separated; nothing else."""
    writer = csv.writer(out or sys.stdout, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if v is None else (v.isoformat() if isinstance(v, _dt.datetime) else v) for v in row])


def json_rows(columns: Sequence[str], rows: Sequence[Sequence[Any]], out=None) -> None:
    """A JSON array of objects, one per row."""
    data = [{c: _jsonable(v) for c, v in zip(columns, row)} for row in rows]
    json.dump(data, out or sys.stdout, indent=None, default=str)
    print(file=out or sys.stdout)
