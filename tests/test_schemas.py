"""Format v1: schema, readers, every validation rule, and the Great Expectations suite.

Bad files in tests/data/bad/ are hand-made variants of tests/data/good/two_runs.csv (rows 1-12:
straightness run R001, X moving, direction Z, at y=500, z=-200; rows 13-24: diagonal run R002,
XY face diagonal from (0, 0, -200) to (1000, 500, -200), direction path). Each breaks exactly one
rule; the test checks rule, file, row, column (and CSV line) of the error.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

import schemas
from schemas import FormatError, read_v1, validate_table, v1
from schemas.errors import RULES
from schemas.rules import run_summary

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good"
BAD = DATA / "bad"
UTC = dt.timezone.utc


# --------------------------------------------------------------------------------------------------
# schema and constants
# --------------------------------------------------------------------------------------------------


def test_point_schema_is_the_contract():
    assert v1.POINT_SCHEMA.names == [
        "machine_id", "run_id", "measured_at", "test", "axis", "direction", "x_mm", "y_mm",
        "z_mm", "error_um", "travel", "temperature_c", "condition", "instrument",
    ]
    assert v1.POINT_SCHEMA.field("measured_at").type == pa.timestamp("us", tz="UTC")
    for c in ("x_mm", "y_mm", "z_mm", "error_um", "temperature_c"):
        assert v1.POINT_SCHEMA.field(c).type == pa.float64()
    assert v1.POINT_SCHEMA.field("temperature_c").nullable
    assert v1.POINT_SCHEMA.field("instrument").nullable
    assert not v1.POINT_SCHEMA.field("error_um").nullable
    assert set(v1.REQUIRED_COLUMNS) | set(v1.OPTIONAL_COLUMNS) == set(v1.COLUMNS)
    assert v1.MAX_ABS_ERROR_UM == 5000


# --------------------------------------------------------------------------------------------------
# good files
# --------------------------------------------------------------------------------------------------


def test_good_two_runs_exact_rows_and_utc():
    r = read_v1(GOOD / "two_runs.csv")
    t = r.table
    assert t.schema == v1.POINT_SCHEMA
    assert t.num_rows == 24
    assert r.warnings == []
    assert r.path == str(GOOD / "two_runs.csv")
    ts = t.column("measured_at").to_pylist()
    # 2024-05-02T08:00:00+02:00 -> 06:00 UTC; 2024-05-02T09:00:00Z stays 09:00 UTC
    assert ts[0] == dt.datetime(2024, 5, 2, 6, 0, 0, tzinfo=UTC)
    assert ts[11] == dt.datetime(2024, 5, 2, 6, 5, 30, tzinfo=UTC)
    assert ts[12] == dt.datetime(2024, 5, 2, 9, 0, 0, tzinfo=UTC)
    assert str(t.schema.field("measured_at").type.tz) == "UTC"
    cond = t.column("condition").to_pylist()
    assert cond[:12] == ["no_load"] * 12  # R001's last six cells empty -> default
    assert cond[12:] == ["cutting"] * 12
    assert t.column("temperature_c").null_count == 12
    assert t.column("instrument").to_pylist()[0] == "XL-80 s/n 1234"
    assert t.column("instrument").null_count == 12
    assert t.column("error_um").to_pylist()[:3] == [0.0, 3.2, 7.9]


def test_good_required_only_other_order_negative_coordinates():
    r = read_v1(GOOD / "required_only.csv")
    t = r.table
    assert t.schema == v1.POINT_SCHEMA and t.num_rows == 10 and r.warnings == []
    assert t.column("machine_id").to_pylist() == ["gantry_7"] * 10
    assert t.column("condition").to_pylist() == ["no_load"] * 10
    assert t.column("temperature_c").null_count == 10
    assert t.column("instrument").null_count == 10
    ts = t.column("measured_at").to_pylist()
    # 2024-01-15T23:59:58.250-05:00 -> 2024-01-16T04:59:58.25Z: crosses midnight in UTC
    assert ts[0] == dt.datetime(2024, 1, 16, 4, 59, 58, 250000, tzinfo=UTC)
    assert ts[9] == dt.datetime(2024, 1, 16, 5, 0, 15, tzinfo=UTC)
    assert t.column("z_mm").to_pylist()[:2] == [-900.0, -700.0]


def test_one_pass_run_is_a_warning_not_a_refusal():
    r = read_v1(GOOD / "one_pass.csv")
    assert r.table.num_rows == 6
    assert len(r.warnings) == 1
    w = r.warnings[0]
    assert "both_travels" in w and "R001" in w and "M01" in w and "no reverse" in w
    assert "one_pass.csv" in w


def _two_runs_edited(path, rows, column: str, value: str):
    """two_runs.csv written to ``path`` with ``column`` set to ``value`` on the data rows
    ``rows`` (1-based, as FormatError counts them); returns ``path``."""
    src = (GOOD / "two_runs.csv").read_text().splitlines()
    col = src[0].split(",").index(column)
    for row in rows:
        cells = src[row].split(",")
        cells[col] = value
        src[row] = ",".join(cells)
    path.write_text("\n".join(src) + "\n")
    return path


def test_temperature_blank_on_some_rows_of_a_run_lands_with_one_warning(tmp_path):
    """R001 read 20.1-20.4 °C; two of its cells blank (a sensor's dropouts, rows 3 and 7): the
    file lands with every row, the cells null, and one warning naming the first blank row, the
    run and how many. R002, with no temperature at all (run measured without a sensor), is not
    warned of, as in two_runs.csv itself."""
    p = _two_runs_edited(tmp_path / "gaps.csv", (3, 7), "temperature_c", "")
    r = read_v1(p)
    assert r.table.num_rows == 24
    blank = [i for i, t in enumerate(r.table.column("temperature_c").to_pylist()) if t is None]
    assert blank == [2, 6] + list(range(12, 24))
    (w,) = r.warnings
    assert w.startswith(f"{p}: row 3: run 'R001' of machine 'M01': temperature_c blank on 2 of its 12 rows;")
    assert "[rule temperature_gaps]" in w



def test_a_run_partly_cutting_lands_with_one_warning(tmp_path):
    """R002 is cutting on every row; its last eight cells left blank (a condition written on a
    run's first rows only) make them no_load: the file lands with every row as written (blank is
    no_load, contracts §1), and one warning names the first row whose condition differs from its
    run's first, the run and how many rows are cutting. R001, no_load throughout (half of it
    blank), is not warned of."""
    p = _two_runs_edited(tmp_path / "mixed.csv", range(17, 25), "condition", "")
    r = read_v1(p)
    assert r.table.column("condition").to_pylist()[12:] == ["cutting"] * 4 + ["no_load"] * 8
    (w,) = r.warnings
    assert w.startswith(f"{p}: row 17: run 'R002' of machine 'M01': condition cutting on 4 of its 12 rows")
    assert "[rule condition_mix]" in w

def test_a_run_stamped_once_lands_with_one_warning_on_its_untimed_passes(tmp_path):
    """R001's twelve points all stamped 08:00:00+02:00 (a tool that stamps the run, not the
    reading): the file lands with every row, and one warning names the first row of the first
    such pass, its run and its size, and that the file's order stands in for time."""
    p = _two_runs_edited(tmp_path / "stamped.csv", range(1, 13), "measured_at", "2024-05-02T08:00:00+02:00")
    r = read_v1(p)
    assert r.table.num_rows == 24
    (w,) = r.warnings
    assert w.startswith(f"{p}: row 1: run 'R001' of machine 'M01': the 6 points of its forward pass share one "
                        "measured_at; first of 2 offending passes;")
    assert "their order in the file is taken as the order they were measured in" in w
    assert "[rule untimed_pass]" in w


def test_extra_columns_dropped_with_warning(tmp_path):
    src = (GOOD / "two_runs.csv").read_text().splitlines()
    lines = [src[0] + ",operator,humidity_pct"] + [s + ",ana,41" for s in src[1:]]
    p = tmp_path / "extra.csv"
    p.write_text("\n".join(lines) + "\n")
    r = read_v1(p)
    assert r.table.schema == v1.POINT_SCHEMA and r.table.num_rows == 24
    assert len(r.warnings) == 1
    assert "'operator'" in r.warnings[0] and "'humidity_pct'" in r.warnings[0]
    assert "extra_columns" in r.warnings[0]


def test_bom_crlf_blank_lines_and_quoted_newline(tmp_path):
    src = (GOOD / "two_runs.csv").read_text().splitlines()
    rows = list(src)
    rows[1] = rows[1].replace("XL-80 s/n 1234", '"XL-80\nserial 1234"')
    rows.insert(5, "")  # a blank line: skipped, not a row
    p = tmp_path / "crlf.csv"
    p.write_bytes(b"\xef\xbb\xbf" + "\r\n".join(rows).encode() + b"\r\n")
    t = read_v1(p).table
    assert t.num_rows == 24
    assert t.column("instrument")[0].as_py().replace("\r", "") == "XL-80\nserial 1234"
    assert t.column("machine_id")[0].as_py() == "M01"  # BOM not part of the first name


# --------------------------------------------------------------------------------------------------
# bad CSV files: one per rule
# --------------------------------------------------------------------------------------------------

# file, rule, row, column, text that must appear
BAD_CASES = [
    ("empty.csv", "empty_file", None, None, "empty"),
    ("header_only.csv", "empty_file", None, None, "header only"),
    ("ragged_row.csv", "csv_syntax", 4, None, "15 fields where the header has 14"),
    ("not_utf8.csv", "csv_syntax", 3, "instrument", "UTF-8"),
    ("duplicate_column.csv", "duplicate_column", None, "error_um", "2 times"),
    ("missing_required_column.csv", "required_column", None, "travel", "missing"),
    ("non_numeric.csv", "type", 7, "y_mm", "'5OO.0'"),
    ("decimal_comma.csv", "type", 3, "error_um", "'7,9'"),
    ("bad_timestamp.csv", "type", 2, "measured_at", "'02/05/2024 08:00:30'"),
    ("naive_timestamp.csv", "timestamp_offset", 5, "measured_at", "no UTC offset"),
    ("missing_value.csv", "missing_value", 9, "run_id", "empty cell"),
    ("nan_error.csv", "finite", 6, "error_um", "(value nan)"),
    ("inf_position.csv", "finite", 8, "x_mm", "(value inf)"),
    ("bad_machine_id.csv", "id_pattern", 13, "machine_id", "'M 01'"),
    ("bad_test.csv", "vocabulary", 1, "test", "'flatness'"),
    ("bad_travel.csv", "vocabulary", 10, "travel", "did you mean 'reverse'?"),
    ("bad_condition.csv", "vocabulary", 14, "condition", "'loaded'"),
    ("axis_for_test.csv", "axis_for_test", 1, "axis", "'XY'"),
    ("path_only_diagonal.csv", "path_only_diagonal", 1, "direction", "only for diagonal"),
    ("direction_is_axis.csv", "direction_is_axis", 1, "direction", "must differ"),
    ("error_is_position_mm.csv", "error_range", 6, "error_um", "looks like mm, expected um"),
    ("error_in_nm.csv", "error_range", 3, "error_um", "looks like nm, expected um"),
    ("temperature_kelvin.csv", "temperature_range", 2, "temperature_c", "kelvin"),
    ("run_consistency.csv", "run_consistency", 8, "direction", "'R001'"),
    ("moving_axis_still.csv", "moving_axes", 1, "y_mm", "should move"),
    ("fixed_axis_wanders.csv", "fixed_axes", 4, "y_mm", "2.5 mm from the run's median"),
    ("diagonal_axis_still.csv", "moving_axes", 13, "z_mm", "'R002'"),
    ("diagonal_extra_axis.csv", "fixed_axes", 13, "z_mm", "axis Z should stay fixed"),
    ("diagonal_not_straight.csv", "diagonal_line", 16, "y_mm", "off the straight line"),
    ("duplicate_point.csv", "duplicate_point", 5, "x_mm", "as row 4"),
    ("short_pass.csv", "min_points", 7, "travel", "reverse pass has 3 points"),
]


@pytest.mark.parametrize("name,rule,row,column,text", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_file_names_rule_file_row_column(name, rule, row, column, text):
    path = BAD / name
    with pytest.raises(FormatError) as info:
        read_v1(path)
    err = info.value
    msg = str(err)
    assert isinstance(err, ValueError)
    assert err.rule == rule, msg
    assert err.row == row, msg
    assert err.column == column, msg
    assert err.path == str(path)
    assert msg.startswith(f"{path}: ")
    assert f"rule {rule}" in msg
    assert text in msg, msg
    if row is not None:
        assert f"row {row}" in msg
        assert f"CSV line {row + 1}" in msg  # no blank lines in these files
    if column is not None:
        assert f"column {column}" in msg


def test_every_refusal_rule_has_a_bad_file():
    covered = {c[1] for c in BAD_CASES}
    refusal_rules = {r for r, text in RULES.items() if not text.startswith("WARNING")}
    # file_format is a Parquet matter, covered by test_parquet_garbage below
    assert refusal_rules - covered == {"file_format"}


def test_required_column_with_stray_space_gets_a_hint(tmp_path):
    src = (GOOD / "two_runs.csv").read_text().replace("error_um,", " error_um,", 1)
    p = tmp_path / "space.csv"
    p.write_text(src)
    with pytest.raises(FormatError) as info:
        read_v1(p)
    assert (info.value.rule, info.value.column) == ("required_column", "error_um")
    assert "found ' error_um'" in str(info.value)


def test_run_level_message_names_machine_and_run():
    with pytest.raises(FormatError) as info:
        read_v1(BAD / "fixed_axis_wanders.csv")
    msg = str(info.value)
    assert "run 'R001' of machine 'M01'" in msg and "(value 502.5)" in msg


def test_message_format_exact():
    with pytest.raises(FormatError) as info:
        read_v1(BAD / "non_numeric.csv")
    p = BAD / "non_numeric.csv"
    assert str(info.value) == (
        f"{p}: row 7, column y_mm: not a number (expected a decimal float, e.g. 12.5 or -3e-2) "
        "(value '5OO.0') [rule type; CSV line 8]"
    )
    assert info.value.value == "5OO.0"


def test_format_error_pickles():
    import pickle

    with pytest.raises(FormatError) as info:
        read_v1(BAD / "duplicate_point.csv")
    e = pickle.loads(pickle.dumps(info.value))
    assert str(e) == str(info.value)
    assert (e.path, e.row, e.column, e.value, e.rule, e.line) == (
        info.value.path, 5, "x_mm", 600.0, "duplicate_point", 6)
    # the same target, travel and time twice: a point recorded twice, not a repeated pass
    assert "one point recorded twice (a repeated pass is taken at another time)" in str(e)


def test_repeated_bidirectional_cycles_in_one_run_are_accepted(tmp_path):
    """ISO 230-2 measures five bidirectional cycles in one set-up: the same targets and travel at
    other times under one run_id are repeated passes (not duplicates), every point is kept, and
    no warning is raised."""
    head = "machine_id,run_id,measured_at,test,axis,direction,x_mm,y_mm,z_mm,error_um,travel"
    t0 = dt.datetime(2024, 5, 2, 8, 0, tzinfo=dt.timezone(dt.timedelta(hours=2)))
    targets = [0.0, 180.0, 420.0, 600.0, 1000.0]
    rows, k = [head], 0
    for cycle in range(3):
        for travel, xs in (("forward", targets), ("reverse", targets[::-1])):
            for x in xs:
                t = (t0 + dt.timedelta(seconds=30 * k)).isoformat()
                rows.append(f"M01,R001,{t},straightness,X,Z,{x},500.0,-200.0,{0.01 * x + cycle:.3f},{travel}")
                k += 1
    p = tmp_path / "cycles.csv"
    p.write_text("\n".join(rows) + "\n")
    r = read_v1(p)
    assert r.table.num_rows == 30
    assert r.warnings == []
    assert r.table.column("run_id").unique().to_pylist() == ["R001"]
    # the same rows with one point's time copied onto the next: refused, naming that row
    rows[2] = rows[2].replace(rows[2].split(",")[2], rows[1].split(",")[2]).replace(",180.0,", ",0.0,")
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(FormatError, match="row 2, column x_mm: .*duplicate point.*as row 1") as info:
        read_v1(p)
    assert info.value.rule == "duplicate_point"


def test_csv_line_differs_from_row_after_blank_line(tmp_path):
    src = (BAD / "non_numeric.csv").read_text().splitlines()
    src.insert(3, "")
    p = tmp_path / "blank.csv"
    p.write_text("\n".join(src) + "\n")
    with pytest.raises(FormatError) as info:
        read_v1(p)
    assert info.value.row == 7 and info.value.line == 9
    assert "CSV line 9" in str(info.value)


def test_diagonal_line_tolerance_scales_with_length():
    """A 0.3 mm offset on a 1118 mm diagonal is inside FIXED_AXIS_TOL_MM + 1e-4 L = 0.61 mm."""
    t = read_v1(GOOD / "two_runs.csv").table
    y = np.array(t.column("y_mm").to_pylist())
    y[15] += 0.3 / np.cos(np.arctan(0.5))  # 0.3 mm perpendicular to the XY diagonal
    ok = t.set_column(7, "y_mm", pa.array(y))
    assert validate_table(ok, "shifted-0.3") == []
    y[15] += 2.0
    with pytest.raises(FormatError) as info:
        validate_table(t.set_column(7, "y_mm", pa.array(y)), "shifted-2.3")
    assert info.value.rule == "diagonal_line" and info.value.row == 16


def test_suspect_mm_warning_for_tiny_error_span():
    t = read_v1(GOOD / "two_runs.csv").table
    e = pc.multiply(t.column("error_um"), 1e-3)  # written in mm: spans 0.0096 "um"
    w = validate_table(t.set_column(9, "error_um", e), "mm-file")
    assert len(w) == 2 and all("suspect_mm" in s and "looks like mm" in s for s in w)


# --------------------------------------------------------------------------------------------------
# Parquet
# --------------------------------------------------------------------------------------------------


def _good_table() -> pa.Table:
    return read_v1(GOOD / "two_runs.csv").table


def test_parquet_roundtrip(tmp_path):
    t = _good_table()
    p = tmp_path / "good.parquet"
    pq.write_table(t, p)
    r = read_v1(p)
    assert r.table.equals(t) and r.warnings == []


def test_parquet_foreign_types_accepted(tmp_path):
    """Types other tools write: dictionary/large strings, float32, int coordinates, ns timestamps
    in a non-UTC zone, no optional columns but an extra one."""
    t = _good_table()
    ts_berlin = pc.cast(t.column("measured_at"), pa.timestamp("ns", tz="Europe/Berlin"))
    foreign = pa.table({
        "machine_id": pc.dictionary_encode(t.column("machine_id")),
        "run_id": pc.cast(t.column("run_id"), pa.large_string()),
        "measured_at": ts_berlin,
        "test": pc.dictionary_encode(t.column("test")),
        "axis": t.column("axis"),
        "direction": t.column("direction"),
        "x_mm": pc.cast(t.column("x_mm"), pa.int32()),
        "y_mm": pc.cast(t.column("y_mm"), pa.int64()),
        "z_mm": pc.cast(t.column("z_mm"), pa.float32()),
        "error_um": pc.cast(t.column("error_um"), pa.float32()),
        "travel": pc.cast(t.column("travel"), pa.large_string()),
        "operator": pa.array(["ana"] * t.num_rows),
    })
    p = tmp_path / "foreign.parquet"
    pq.write_table(foreign, p)
    r = read_v1(p)
    out = r.table
    assert out.schema == v1.POINT_SCHEMA and out.num_rows == 24
    assert out.column("measured_at").to_pylist() == t.column("measured_at").to_pylist()
    assert out.column("x_mm").to_pylist() == t.column("x_mm").to_pylist()
    # float32 widens exactly: 3.2 becomes the float32 nearest to 3.2 (|diff| < 1e-6 um)
    np.testing.assert_allclose(out.column("error_um").to_numpy(),
                               t.column("error_um").to_numpy(), atol=1e-6)
    assert out.column("condition").to_pylist() == ["no_load"] * 24
    assert len(r.warnings) == 1 and "'operator'" in r.warnings[0]


def test_parquet_iso_string_timestamps(tmp_path):
    t = _good_table()
    iso = pa.array([
        (v.astimezone(dt.timezone(dt.timedelta(hours=-3)))).isoformat()
        for v in t.column("measured_at").to_pylist()
    ])
    p = tmp_path / "iso.parquet"
    pq.write_table(t.set_column(2, "measured_at", iso), p)
    out = read_v1(p).table
    assert out.column("measured_at").equals(t.column("measured_at"))


def test_parquet_naive_timestamps_refused(tmp_path):
    t = _good_table()
    naive = pc.cast(t.column("measured_at"), pa.timestamp("us"))
    p = tmp_path / "naive.parquet"
    pq.write_table(t.set_column(2, "measured_at", naive), p)
    with pytest.raises(FormatError) as info:
        read_v1(p)
    e = info.value
    assert (e.rule, e.row, e.column) == ("timestamp_offset", 1, "measured_at")
    assert "naive.parquet" in str(e) and "CSV line" not in str(e)


def test_parquet_error_in_mm_refused(tmp_path):
    t = _good_table()
    e = t.column("error_um").to_numpy().copy()
    e[20] = 6000.0  # a length in mm; coordinates here reach 1000 mm
    x = t.column("x_mm").to_numpy().copy() * 10.0
    y = t.column("y_mm").to_numpy().copy() * 10.0
    bad = t.set_column(9, "error_um", pa.array(e, pa.float32()))
    bad = bad.set_column(6, "x_mm", pa.array(x)).set_column(7, "y_mm", pa.array(y))
    p = tmp_path / "mm.parquet"
    pq.write_table(bad, p)
    with pytest.raises(FormatError) as info:
        read_v1(p)
    err = info.value
    assert (err.rule, err.row, err.column, err.value) == ("error_range", 21, "error_um", 6000.0)
    assert "looks like mm, expected um" in str(err)


def test_parquet_wrong_column_type_refused(tmp_path):
    t = _good_table()
    p = tmp_path / "intid.parquet"
    pq.write_table(t.set_column(0, "machine_id", pa.array(np.arange(24))), p)
    with pytest.raises(FormatError) as info:
        read_v1(p)
    assert (info.value.rule, info.value.column) == ("type", "machine_id")
    assert "int64" in str(info.value)


def test_parquet_without_rows_refused(tmp_path):
    p = tmp_path / "empty.parquet"
    pq.write_table(_good_table().slice(0, 0), p)
    with pytest.raises(FormatError) as info:
        read_v1(p)
    assert info.value.rule == "empty_file" and "empty.parquet" in str(info.value)


def test_parquet_garbage(tmp_path):
    p = tmp_path / "garbage.parquet"
    p.write_bytes(b"this is not parquet at all\n" * 10)
    with pytest.raises(FormatError) as info:
        read_v1(p)
    assert info.value.rule == "file_format" and "garbage.parquet" in str(info.value)


# --------------------------------------------------------------------------------------------------
# validate_table on tables from other code
# --------------------------------------------------------------------------------------------------


def test_validate_table_nulls_in_non_nullable_field():
    t = _good_table()
    runs = t.column("run_id").to_pylist()
    runs[3] = None
    bad = pa.Table.from_arrays(
        [pa.array(runs) if n == "run_id" else t.column(n) for n in t.column_names],
        schema=v1.POINT_SCHEMA)
    with pytest.raises(FormatError) as info:
        validate_table(bad, "<sim M01>")
    assert (info.value.rule, info.value.row, info.value.column) == ("missing_value", 4, "run_id")
    assert str(info.value).startswith("<sim M01>: row 4, column run_id")


def test_validate_table_returns_warnings_and_accepts_missing_optionals():
    t = _good_table().slice(0, 6).drop_columns(["temperature_c", "condition", "instrument"])
    w = validate_table(t, "<sim>")
    assert len(w) == 1 and "both_travels" in w[0]


def test_many_runs_first_offender_found_vectorised():
    """200 runs of 50 points; run 137 has a fixed axis off by 0.8 mm at its 7th point."""
    n_runs, n = 200, 25
    x = np.concatenate([np.linspace(0.0, 2000.0, n), np.linspace(2000.0, 0.0, n)])
    k = 2 * n
    cols = {
        "machine_id": pa.array(["M7"] * (n_runs * k)),
        "run_id": pa.array(np.repeat([f"R{i:03d}" for i in range(n_runs)], k)),
        "measured_at": pa.array(
            np.datetime64("2024-01-01T00:00:00", "us") + np.arange(n_runs * k) * 10**6
        ).cast(pa.timestamp("us", tz="UTC")),
        "test": pa.array(["straightness"] * (n_runs * k)),
        "axis": pa.array(["X"] * (n_runs * k)),
        "direction": pa.array(["Y"] * (n_runs * k)),
        "x_mm": pa.array(np.tile(x, n_runs)),
        "y_mm": pa.array(np.repeat(np.arange(n_runs) * 10.0 - 1000.0, k)),
        "z_mm": pa.array(np.full(n_runs * k, 0.0)),
        "error_um": pa.array(np.sin(np.arange(n_runs * k))),
        "travel": pa.array((["forward"] * n + ["reverse"] * n) * n_runs),
    }
    t = pa.table(cols)
    assert validate_table(t, "<fleet>") == []
    z = np.zeros(n_runs * k)
    z[137 * k + 6] = 0.8
    with pytest.raises(FormatError) as info:
        validate_table(t.set_column(8, "z_mm", pa.array(z)), "<fleet>")
    e = info.value
    assert (e.rule, e.row, e.column, e.value) == ("fixed_axes", 137 * k + 7, "z_mm", 0.8)
    assert "'R137'" in str(e)
    s = run_summary(schemas.coerce_table(t.set_column(8, "z_mm", pa.array(z)), "<fleet>"))
    assert s.num_rows == n_runs
    assert s.column("fixed_dev_max_mm").to_numpy()[137] == pytest.approx(0.8)
    assert s.column("min_pass_points").to_pylist() == [n] * n_runs


# --------------------------------------------------------------------------------------------------
# Great Expectations suite (one GX context per process; each table validated once)
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gx_results():
    """Three suite runs in all (GX import and set-up dominate: one context per process)."""
    from schemas.expectations import run_suite

    good = _good_table()
    e = good.column("error_um").to_numpy().copy()
    e[2] = 7900.0  # row 3: out of range
    trav = good.column("travel").to_pylist()
    trav[12] = "Forward"  # row 13: bad vocabulary
    y = good.column("y_mm").to_numpy().copy()
    y[15] += 2.0  # row 16: diagonal run R002 no longer straight
    bad = good.set_column(9, "error_um", pa.array(e))
    bad = bad.set_column(10, "travel", pa.array(trav)).set_column(7, "y_mm", pa.array(y))
    one_pass = read_v1(GOOD / "one_pass.csv").table
    return {name: run_suite(t) for name, t in [("good", good), ("bad", bad),
                                               ("one_pass", one_pass)]}


def test_gx_suite_passes_on_good_data(gx_results):
    r = gx_results["good"]
    assert r.success, r.failures
    assert r.failures == [] and r.warnings == []
    assert r.n_rows == 24
    assert r.statistics["n_runs"] == 2
    assert r.statistics["evaluated_expectations"] >= 30
    assert r.statistics["unsuccessful_expectations"] == 0


def test_gx_suite_fails_on_out_of_range_error(gx_results):
    r = gx_results["bad"]
    assert not r.success
    f = [s for s in r.failures if "error_um" in s and "between" in s]
    assert len(f) == 1, r.failures
    assert "7900.0" in f[0] and "rows [3]" in f[0]  # the value and its 1-based row


def test_gx_suite_fails_on_bad_vocabulary(gx_results):
    r = gx_results["bad"]
    f = [s for s in r.failures if "travel" in s and "in_set" in s]
    assert len(f) == 1 and "'Forward'" in f[0] and "rows [13]" in f[0], r.failures


def test_gx_suite_run_level_rules(gx_results):
    r = gx_results["bad"]
    f = [s for s in r.failures if "line_dev_ratio" in s]
    assert len(f) == 1 and "M01/R002" in f[0], r.failures
    # exactly these three problems, nothing spurious
    assert len(r.failures) == 3, r.failures


def test_gx_suite_one_pass_is_warning(gx_results):
    r = gx_results["one_pass"]
    assert r.success, r.failures
    assert len(r.warnings) == 1 and "n_travels" in r.warnings[0] and "M01/R001" in r.warnings[0]
