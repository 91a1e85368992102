"""``FormatError`` and the catalogue of v1 rule ids."""

from __future__ import annotations

from typing import Any

#: Every rule the reader applies, by id -> one-line statement. ``FormatError.rule`` is one of
#: these; warnings carry ``[rule <id>]`` too. Kept in the order the checks run.
RULES: dict[str, str] = {
    "file_format": "the file is a readable CSV (UTF-8, comma, header) or Parquet file",
    "empty_file": "the file has a header and at least one data row",
    "csv_syntax": "every CSV row has as many fields as the header, in UTF-8",
    "duplicate_column": "no column name appears twice",
    "required_column": "every required v1 column is present",
    "type": "every cell parses as its column's type (float, string, ISO 8601 timestamp)",
    "timestamp_offset": "measured_at carries a UTC offset ('Z' or +hh:mm); naive times are refused",
    "missing_value": "required columns have no empty cells",
    "finite": "float cells are finite (no NaN, inf)",
    "id_pattern": "machine_id and run_id match ID_PATTERN",
    "vocabulary": "test, axis, direction, travel, condition take their v1 values",
    "axis_for_test": "straightness axis is X/Y/Z; diagonal axis is XY/YZ/ZX/XYZ",
    "path_only_diagonal": "direction 'path' only in diagonal runs",
    "direction_is_axis": "a straightness run's direction differs from its moving axis",
    "error_range": "|error_um| < MAX_ABS_ERROR_UM",
    "temperature_range": "temperature_c within TEMPERATURE_RANGE_C (structure temperature in degC)",
    "run_consistency": "one test, axis and direction per run (machine_id, run_id)",
    "moving_axes": "every axis named in `axis` moves during the run",
    "fixed_axes": "axes not named in `axis` stay within FIXED_AXIS_TOL_MM of the run's median",
    "diagonal_line": "a diagonal run's points lie on one straight line",
    "duplicate_point": "no two points share machine, run, travel, position and measured_at",
    "min_points": "each pass (run, travel) has at least MIN_POINTS_PER_PASS points",
    # warnings (the file is still accepted)
    "extra_columns": "WARNING: columns beyond v1 are dropped",
    "both_travels": "WARNING: a run has both a forward and a reverse pass",
    "reading_error": "WARNING: a reading disagrees with its run's other passes at the same target "
                     "(fitting.outliers; fit and diagnose leave it out)",
    "suspect_mm": "WARNING: a run's error_um span is implausibly small (values in mm?)",
}


def format_message(
    path: str,
    row: int | None,
    column: str | None,
    what: str,
    value: Any = None,
    rule: str | None = None,
    line: int | None = None,
) -> str:
    """``"{path}: row {row}, column {column}: {what} (value {value!r})"`` plus a ``[rule ...]`` tail.

    Parts that are unknown are left out: ``row`` for file-level errors, ``column`` when none
    applies, ``value`` when there is none (``None``). ``line`` (CSV physical line) is appended in
    the tail, so the leading part keeps the contract's shape.
    """
    where = [str(path)]
    loc = []
    if row is not None:
        loc.append(f"row {row}")
    if column is not None:
        loc.append(f"column {column}")
    head = where[0] + (": " + ", ".join(loc) if loc else "")
    msg = f"{head}: {what}"
    if value is not None:
        msg += f" (value {value!r})"
    tail = []
    if rule is not None:
        tail.append(f"rule {rule}")
    if line is not None:
        tail.append(f"CSV line {line}")
    if tail:
        msg += " [" + "; ".join(tail) + "]"
    return msg


class FormatError(ValueError):
    """A v1 file (or table) that breaks a rule of the format.

    Attributes
    ----------
    path : str
        The file (or the label given to ``validate_table``).
    row : int or None
        1-based data row (the header is not counted; CSV line = row + 1 when the file has no
        blank lines or quoted line breaks, ``line`` gives the exact line). None for file-level
        errors.
    column : str or None
        The offending column.
    value : object
        The offending cell (raw text for CSV parse errors), or None.
    rule : str
        A key of :data:`schemas.errors.RULES`.
    line : int or None
        Physical CSV line of the row, when known.
    """

    def __init__(
        self,
        path: str,
        row: int | None,
        column: str | None,
        what: str,
        value: Any = None,
        rule: str = "type",
        line: int | None = None,
    ) -> None:
        self.path = str(path)
        self.row = row
        self.column = column
        self.value = value
        self.rule = rule
        self.what = what
        self.line = line
        super().__init__(format_message(self.path, row, column, what, value, rule, line))

    def __reduce__(self):
        # picklable across processes (the default would call FormatError(message))
        return (FormatError, (self.path, self.row, self.column, self.what, self.value,
                              self.rule, self.line))

    def with_line(self, line: int | None) -> "FormatError":
        """A copy that also names the CSV physical line."""
        return FormatError(self.path, self.row, self.column, self.what, self.value, self.rule, line)
