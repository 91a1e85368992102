"""Bring a table read from CSV, Parquet or other code to ``POINT_SCHEMA``, or say precisely why not.

Everything here is column-at-a-time pyarrow compute. When a whole-column conversion fails, the
first offending cell is found by bisection over prefixes (O(log n) vectorised casts), never by a
per-row Python loop.
"""

from __future__ import annotations

from typing import Callable

import pyarrow as pa
import pyarrow.compute as pc

from . import v1
from .errors import FormatError

#: Intermediate timestamp type for parsing text: ISO 8601 strings may carry up to nine fractional
#: digits, which the microsecond parser refuses; they are parsed at ns and truncated to µs.
_PARSE_TS_TYPE = pa.timestamp("ns", tz="UTC")
_NAIVE_TS_TYPE = pa.timestamp("ns")


def is_text(t: pa.DataType) -> bool:
    """True for string-like Arrow types (string, large_string, string_view, dictionary of those)."""
    if pa.types.is_dictionary(t):
        return is_text(t.value_type)
    return (
        pa.types.is_string(t)
        or pa.types.is_large_string(t)
        or (hasattr(pa.types, "is_string_view") and pa.types.is_string_view(t))
    )


def _is_numeric(t: pa.DataType) -> bool:
    return pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_decimal(t)


def first_failure(arr: pa.Array, ok: Callable[[pa.Array], bool]) -> int:
    """Index of the first element of ``arr`` for which the prefix test ``ok`` starts to fail.

    ``ok(prefix)`` must be monotone (True for every prefix shorter than the first bad element,
    False for the rest) and ``ok(arr)`` must be False. Bisection: ~log2(n) calls of ``ok``.
    """
    lo, hi = 0, len(arr)  # arr[:lo] passes, arr[:hi] fails
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(arr.slice(0, mid)):
            lo = mid
        else:
            hi = mid
    return lo


def _casts(target: pa.DataType) -> Callable[[pa.Array], bool]:
    def ok(a: pa.Array) -> bool:
        try:
            pc.cast(a, target)
            return True
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            return False

    return ok


def _blank_to_null(arr: pa.Array) -> pa.Array:
    """Empty (or all-blank) strings -> null, in a ``pa.string()`` array."""
    arr = pc.cast(arr, pa.string())
    blank = pc.equal(pc.utf8_trim_whitespace(arr), "")
    if pc.any(blank).as_py():
        arr = pc.if_else(blank, pa.scalar(None, pa.string()), arr)
    return arr


def first_null_row(arr: pa.Array) -> int | None:
    """1-based row of the first null in ``arr``, or None."""
    if arr.null_count == 0:
        return None
    return pc.index(arr.is_null(), True).as_py() + 1


def _require_complete(arr: pa.Array, name: str, path: str) -> None:
    row = first_null_row(arr)
    if row is not None:
        raise FormatError(
            path, row, name,
            f"empty cell in required column {name} ({arr.null_count} empty in all)",
            None, rule="missing_value",
        )


def _to_string(arr: pa.Array, name: str, path: str) -> pa.Array:
    if pa.types.is_null(arr.type):
        return pa.nulls(len(arr), pa.string())
    if not is_text(arr.type):
        raise FormatError(
            path, None, name,
            f"expected text, found a column of type {arr.type}", None, rule="type",
        )
    return _blank_to_null(arr)


def _to_float(arr: pa.Array, name: str, path: str) -> pa.Array:
    t = arr.type
    if pa.types.is_float64(t):
        return arr
    if pa.types.is_null(t):
        return pa.nulls(len(arr), pa.float64())
    if _is_numeric(t):
        # float32/16 widen exactly; integers and decimals are exact up to 2**53.
        return pc.cast(arr, pa.float64(), safe=False)
    if is_text(t):
        s = _blank_to_null(arr)
        try:
            return pc.cast(s, pa.float64())
        except pa.ArrowInvalid:
            i = first_failure(s, _casts(pa.float64()))
            raise FormatError(
                path, i + 1, name, "not a number (expected a decimal float, e.g. 12.5 or -3e-2)",
                s[i].as_py(), rule="type",
            ) from None
    raise FormatError(
        path, None, name, f"expected a float, found a column of type {t}", None, rule="type",
    )


def _to_timestamp(arr: pa.Array, name: str, path: str) -> pa.Array:
    t = arr.type
    if pa.types.is_null(t):
        return pa.nulls(len(arr), v1.TIMESTAMP_TYPE)
    if pa.types.is_timestamp(t):
        if t.tz is None:
            valid = arr.drop_null()
            first = valid[0].as_py().isoformat() if len(valid) else None
            raise FormatError(
                path, 1 if len(valid) else None, name,
                "timestamp column has no time zone (naive local times); v1 needs instants with "
                "a UTC offset (write timestamps with tz, e.g. UTC)",
                first, rule="timestamp_offset",
            )
        # Arrow stores tz-aware timestamps as UTC instants: only the unit and the label change.
        # Sub-microsecond digits are truncated (far below any measurement's timing).
        return pc.cast(arr, v1.TIMESTAMP_TYPE, safe=False)
    if pa.types.is_date(t):
        raise FormatError(
            path, 1, name, "a date without time and UTC offset; v1 needs an ISO 8601 instant",
            str(arr[0].as_py()) if len(arr) else None, rule="timestamp_offset",
        )
    if is_text(t):
        s = _blank_to_null(arr)
        try:
            ts = pc.cast(s, _PARSE_TS_TYPE)
        except pa.ArrowInvalid:
            i = first_failure(s, _casts(_PARSE_TS_TYPE))
            value = s[i].as_py()
            if _casts(_NAIVE_TS_TYPE)(s.slice(i, 1)):
                raise FormatError(
                    path, i + 1, name,
                    "timestamp has no UTC offset: append 'Z' or +hh:mm (e.g. "
                    "2024-05-02T08:15:00Z); naive local times are refused",
                    value, rule="timestamp_offset",
                ) from None
            raise FormatError(
                path, i + 1, name,
                "not an ISO 8601 timestamp with UTC offset (e.g. 2024-05-02T08:15:00+02:00)",
                value, rule="type",
            ) from None
        return pc.cast(ts, v1.TIMESTAMP_TYPE, safe=False)
    raise FormatError(
        path, None, name,
        f"expected an ISO 8601 timestamp with UTC offset, found a column of type {t}",
        None, rule="type",
    )


def _closest_names(missing: str, present: list[str]) -> list[str]:
    key = missing.strip().lower()
    return [p for p in present if p.strip().lower() == key and p != missing]


def coerce_table(table: pa.Table, path: str, warnings: list[str] | None = None) -> pa.Table:
    """Return ``table`` as a ``POINT_SCHEMA`` table (single chunk per column).

    Parameters
    ----------
    table : pa.Table
        Any table with (at least) the required v1 columns; text, numeric and timestamp columns
        of any Arrow flavour (see the module docstring of :mod:`schemas.readers`).
    path : str
        Label for error messages (the file name).
    warnings : list of str, optional
        Receives a warning naming columns beyond v1, which are dropped.

    Raises
    ------
    FormatError
        rules ``duplicate_column``, ``required_column``, ``empty_file``, ``type``,
        ``timestamp_offset``, ``missing_value``.
    """
    names = list(table.column_names)
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise FormatError(
                path, None, n, f"column appears {names.count(n)} times in the header", None,
                rule="duplicate_column",
            )
        seen.add(n)
    for req in v1.REQUIRED_COLUMNS:
        if req not in seen:
            near = _closest_names(req, names)
            hint = f"; found {near[0]!r} (check case and spaces)" if near else ""
            raise FormatError(
                path, None, req,
                f"required column {req} is missing{hint}; the file has columns {names}",
                None, rule="required_column",
            )
    extra = [n for n in names if n not in v1.COLUMNS]
    if extra and warnings is not None:
        warnings.append(
            f"{path}: columns not in format v1 dropped: {', '.join(map(repr, extra))} "
            "[rule extra_columns]"
        )
    if table.num_rows == 0:
        raise FormatError(
            path, None, None, "no data rows (header only)", None, rule="empty_file",
        )

    n = table.num_rows
    arrays: list[pa.Array] = []
    for field in v1.POINT_SCHEMA:
        name = field.name
        if name not in seen:
            if name == "condition":
                arrays.append(pa.repeat(pa.scalar(v1.DEFAULT_CONDITION, pa.string()), n))
            else:
                arrays.append(pa.nulls(n, field.type))
            continue
        col = table.column(name)
        arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
        if pa.types.is_string(field.type):
            arr = _to_string(arr, name, path)
            if name == "condition" and arr.null_count:
                arr = pc.fill_null(arr, v1.DEFAULT_CONDITION)
        elif pa.types.is_float64(field.type):
            arr = _to_float(arr, name, path)
        else:
            arr = _to_timestamp(arr, name, path)
        if not field.nullable:
            _require_complete(arr, name, path)
        arrays.append(arr)
    return pa.Table.from_arrays(arrays, schema=v1.POINT_SCHEMA)
