"""The points file of ``truerail predict`` (contracts §3): where the model's error is wanted.

CSV with ``x_mm,y_mm,z_mm`` and optional ``temperature_c``, ``condition``, ``travel``; any other
columns are carried through to the output unchanged. Defaults (contracts §3): no temperature ->
20 °C, no condition -> ``no_load``, no travel -> the mean of forward and reverse (null).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from schemas.errors import FormatError
from schemas.v1 import CONDITIONS, DEFAULT_CONDITION, TRAVELS

#: Temperature assumed when the points file gives none (contracts §3; ISO 1 reference temperature).
DEFAULT_TEMPERATURE_C = 20.0

QUERY_REQUIRED = ("x_mm", "y_mm", "z_mm")
QUERY_OPTIONAL = ("temperature_c", "condition", "travel")


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def read_query_points(path: str | Path) -> pa.Table:
    """Read a predict points file.

    Returns
    -------
    pa.Table
        The file's columns as read (strings kept as text, so they are written back unchanged),
        plus typed columns ``x_mm, y_mm, z_mm, temperature_c`` (float64), ``condition`` (string)
        and ``travel`` (string or null), replacing the file's own.

    Raises
    ------
    FormatError
        Naming the file, the 1-based data row, the column and the value that broke the rule.
    """
    path = str(path)
    try:
        # every column as text: numbers are parsed below (naming row and column), and the
        # columns carried through are written back exactly as they were (an empty cell stays "")
        with pacsv.open_csv(path, read_options=pacsv.ReadOptions(encoding="utf8")) as head:
            names = head.schema.names
        raw = pacsv.read_csv(
            path,
            read_options=pacsv.ReadOptions(encoding="utf8"),
            convert_options=pacsv.ConvertOptions(column_types={c: pa.string() for c in names},
                                                 strings_can_be_null=False, auto_dict_encode=False),
        )
    except (pa.ArrowInvalid, UnicodeDecodeError) as exc:
        raise FormatError(path, None, None, f"not a readable UTF-8 CSV file: {exc}", rule="file_format") from exc
    if raw.num_rows == 0:
        raise FormatError(path, None, None, "no points (header only or empty file)", rule="empty_file")
    n = raw.num_rows
    out = {name: raw.column(name) for name in raw.column_names}
    for name in QUERY_REQUIRED:
        if name not in out:
            raise FormatError(path, None, name, f"missing required column {name}", rule="required_column")
    for name in QUERY_REQUIRED + ("temperature_c",):
        if name not in out:
            out[name] = pa.array(np.full(n, DEFAULT_TEMPERATURE_C))
            continue
        text = out[name].to_numpy(zero_copy_only=False).astype(str)
        values = np.full(n, np.nan)
        filled = np.char.strip(text) != ""
        if name == "temperature_c":
            values[~filled] = DEFAULT_TEMPERATURE_C
        try:
            values[filled] = text[filled].astype(float)
        except ValueError:
            bad = np.array([not _is_float(t) for t in text[filled]])
            row = int(np.flatnonzero(filled)[np.flatnonzero(bad)[0]])
            raise FormatError(path, row + 1, name, "not a number", str(text[row]), rule="type") from None
        if not np.all(np.isfinite(values)):
            row = _first_bad(~np.isfinite(values))
            raise FormatError(path, row + 1, name, "only finite numbers are accepted", str(text[row]), rule="finite")
        out[name] = pa.array(values)
    for name, vocab, default in (("condition", CONDITIONS, DEFAULT_CONDITION), ("travel", TRAVELS, None)):
        if name not in out:
            out[name] = pa.array([default] * n, pa.string())
            continue
        text = np.char.strip(out[name].to_numpy(zero_copy_only=False).astype(str))
        empty = text == ""
        bad = ~empty & ~np.isin(text, vocab)
        if bad.any():
            row = _first_bad(bad)
            raise FormatError(path, row + 1, name, f"must be one of {', '.join(vocab)} or empty", str(text[row]), rule="vocabulary")
        out[name] = pc.if_else(pa.array(empty), pa.scalar(default, pa.string()), pa.array(text, pa.string()))
    return pa.table(out)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
