"""Measurement interchange format v1 (docs/contracts.md §1): Arrow schema, vocabularies, tolerances.

This module is pure data (it imports only pyarrow) so that writers (``simulator``) and readers
(``schemas.readers``, ``warehouse``) share one definition. Every tolerance below is a named
constant with the reasoning that fixes its value.
"""

from __future__ import annotations

import pyarrow as pa

# --------------------------------------------------------------------------------------------------
# Columns
# --------------------------------------------------------------------------------------------------

#: Arrow type of ``measured_at`` after reading: microseconds are finer than any interferometer
#: trigger (a point takes >= 1 s to settle), and UTC is the only zone stored.
TIMESTAMP_TYPE = pa.timestamp("us", tz="UTC")

#: The v1 point table, columns in contract order. Required columns are non-nullable;
#: ``temperature_c`` and ``instrument`` are optional (nullable); ``condition`` is optional in a file
#: but always filled (``DEFAULT_CONDITION``) once read.
POINT_SCHEMA = pa.schema(
    [
        pa.field("machine_id", pa.string(), nullable=False),
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("measured_at", TIMESTAMP_TYPE, nullable=False),
        pa.field("test", pa.string(), nullable=False),
        pa.field("axis", pa.string(), nullable=False),
        pa.field("direction", pa.string(), nullable=False),
        pa.field("x_mm", pa.float64(), nullable=False),
        pa.field("y_mm", pa.float64(), nullable=False),
        pa.field("z_mm", pa.float64(), nullable=False),
        pa.field("error_um", pa.float64(), nullable=False),
        pa.field("travel", pa.string(), nullable=False),
        pa.field("temperature_c", pa.float64(), nullable=True),
        pa.field("condition", pa.string(), nullable=False),
        pa.field("instrument", pa.string(), nullable=True),
    ]
)

#: All v1 column names, in contract order.
COLUMNS: tuple[str, ...] = tuple(POINT_SCHEMA.names)
#: Columns a file must contain.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "machine_id", "run_id", "measured_at", "test", "axis", "direction",
    "x_mm", "y_mm", "z_mm", "error_um", "travel",
)
#: Columns a file may omit (filled with null, or ``DEFAULT_CONDITION`` for ``condition``).
OPTIONAL_COLUMNS: tuple[str, ...] = ("temperature_c", "condition", "instrument")
#: Float columns; only finite values are accepted (``temperature_c`` may also be null).
FLOAT_COLUMNS: tuple[str, ...] = ("x_mm", "y_mm", "z_mm", "error_um", "temperature_c")
#: Commanded tool-point coordinates, in axis order X, Y, Z.
POSITION_COLUMNS: tuple[str, ...] = ("x_mm", "y_mm", "z_mm")
#: String columns.
STRING_COLUMNS: tuple[str, ...] = tuple(
    f.name for f in POINT_SCHEMA if pa.types.is_string(f.type)
)
#: Identifier columns checked against ``ID_PATTERN``.
ID_COLUMNS: tuple[str, ...] = ("machine_id", "run_id")
#: A run is identified by these columns (``run_id`` is unique within a machine).
RUN_KEY: tuple[str, ...] = ("machine_id", "run_id")

# --------------------------------------------------------------------------------------------------
# Vocabularies
# --------------------------------------------------------------------------------------------------

#: ``machine_id`` / ``run_id``: an alphanumeric first character then up to 63 of ``[A-Za-z0-9_.-]``
#: (contract §1). Safe as a file-name component and a Hive partition value.
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

TESTS: tuple[str, ...] = ("straightness", "diagonal")
#: Moving axis of a straightness run: exactly one axis moves.
STRAIGHTNESS_AXES: tuple[str, ...] = ("X", "Y", "Z")
#: Moving axes of a diagonal run: a face diagonal (two axes) or the body diagonal (three).
DIAGONAL_AXES: tuple[str, ...] = ("XY", "YZ", "ZX", "XYZ")
AXES: tuple[str, ...] = STRAIGHTNESS_AXES + DIAGONAL_AXES
#: Direction of the measured deviation; ``path`` (along the path) only for diagonal runs.
DIRECTIONS: tuple[str, ...] = ("X", "Y", "Z", "path")
#: Directions allowed for a straightness run (and ``direction != axis`` is also required: a
#: deviation along the moving axis is a positioning error, not straightness).
STRAIGHTNESS_DIRECTIONS: tuple[str, ...] = ("X", "Y", "Z")
#: Directions allowed for a diagonal run.
DIAGONAL_DIRECTIONS: tuple[str, ...] = ("X", "Y", "Z", "path")
TRAVELS: tuple[str, ...] = ("forward", "reverse")
CONDITIONS: tuple[str, ...] = ("no_load", "cutting")
#: ``condition`` when the column is absent or a cell is empty (contract §1).
DEFAULT_CONDITION = "no_load"

#: Axis letter -> position column.
AXIS_COLUMN: dict[str, str] = {"X": "x_mm", "Y": "y_mm", "Z": "z_mm"}

# --------------------------------------------------------------------------------------------------
# Tolerances
# --------------------------------------------------------------------------------------------------

#: Largest accepted |error_um| (exclusive), µm. Straightness of large machines is tens to a few
#: hundred µm over many metres (seed paper: 200 µm over 14.3 m uncompensated, the worst of six
#: components); 5 mm of deviation would mean a crashed or unassembled machine, and a laser
#: interferometer loses the beam long before. A value this large is almost always a length in mm
#: (e.g. a position written into the error column), so the error message then says
#: "looks like mm, expected um".
MAX_ABS_ERROR_UM = 5000.0

#: Fewest points per pass (one travel direction of one run). ISO 230-2 asks for at least five
#: target positions per axis; and a straightness pass must keep degrees of freedom after its
#: reference line (2 parameters) is removed.
MIN_POINTS_PER_PASS = 5

#: How far, mm, a coordinate that should stay fixed during a run (the two fixed axes of a
#: straightness run, the non-moving axis of a face diagonal) may lie from the run's median value of
#: that coordinate; an axis named as moving must span more than this. Commanded positions of a fixed axis are
#: nominally identical; tools that write *actual* positions add servo following error (tens of
#: µm) and unit rounding (<= 0.01 mm). 0.5 mm covers those with a margin of 5x, yet is far below
#: the spacing of parallel measurement lines on a machine (tens to hundreds of mm), so a file that
#: merges two lines into one run is caught.
FIXED_AXIS_TOL_MM = 0.5

#: A diagonal run's points must lie on one straight line: largest perpendicular distance, mm, from
#: the run's principal line is ``FIXED_AXIS_TOL_MM + DIAGONAL_LINE_TOL_REL * L`` with L the run's
#: path length (mm). The absolute part covers recording noise as for fixed axes; the relative part,
#: 1e-4 (100 µrad, about 20 arcsec), covers tools that write actual positions along a long
#: path, whose deviation from the commanded line is the machine's angular/squareness error times
#: L (typically tens of µrad). Two different diagonals (face or body) differ by >= 35 degrees, i.e.
#: hundreds of mm over a metre, so a merged or mislabelled run is still caught.
DIAGONAL_LINE_TOL_REL = 1e-4

#: Accepted machine-structure temperature, °C, (low, high) exclusive. Machines are measured in
#: workshops held at 20 °C ± a few kelvin (ISO 230-3 thermal tests stay within the shop's range);
#: structure below -10 °C or above 60 °C is not an operating machine. Typical slips: kelvin
#: (~293) and Fahrenheit (~68) both fall outside and get a hint in the message.
TEMPERATURE_RANGE_C = (-10.0, 60.0)

#: A run whose error_um values all lie within this span (µm) is suspicious: laser-interferometer
#: straightness noise alone is >= 0.1 µm (air turbulence) and real axes deviate by >= 1 µm over a
#: metre, so a span this small suggests values written in mm. Only a warning: it cannot be proven.
SUSPECT_MM_SPAN_UM = 0.05

__all__ = [
    "TIMESTAMP_TYPE", "POINT_SCHEMA", "COLUMNS", "REQUIRED_COLUMNS", "OPTIONAL_COLUMNS",
    "FLOAT_COLUMNS", "POSITION_COLUMNS", "STRING_COLUMNS", "ID_COLUMNS", "RUN_KEY", "ID_PATTERN",
    "TESTS", "STRAIGHTNESS_AXES", "DIAGONAL_AXES", "AXES", "DIRECTIONS",
    "STRAIGHTNESS_DIRECTIONS", "DIAGONAL_DIRECTIONS", "TRAVELS", "CONDITIONS",
    "DEFAULT_CONDITION", "AXIS_COLUMN", "MAX_ABS_ERROR_UM", "MIN_POINTS_PER_PASS",
    "FIXED_AXIS_TOL_MM", "DIAGONAL_LINE_TOL_REL", "TEMPERATURE_RANGE_C", "SUSPECT_MM_SPAN_UM",
]
