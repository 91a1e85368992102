"""The v1 rules as a Great Expectations 1.x suite (for Dagster asset checks and data docs).

Two GX expectation suites run on two pandas frames built from the table:

- ``truerail_v1_points``: one row per point; cell rules (nulls, ids, vocabularies, the
  test/axis and axis/direction pairs as derived ``test_axis`` / ``axis_direction`` columns, error
  and temperature ranges, finite positions, unique points).
- ``truerail_v1_runs``: one row per run from :func:`schemas.rules.run_summary`; the run-level
  rules GX cannot express on points (one test/axis/direction per run, moving and fixed axes,
  diagonal collinearity, points per pass), as between-expectations on derived columns. The
  two warning rules (both travels, suspicious error span) have GX severity ``warning``: they are
  reported in ``SuiteResult.warnings`` and do not fail the suite.

GX is imported lazily (it takes seconds) with analytics and progress bars off; the context,
suites and validation definitions are built once per process and reused.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from . import v1

__all__ = ["SuiteResult", "run_suite", "POINT_SUITE_NAME", "RUN_SUITE_NAME"]

POINT_SUITE_NAME = "truerail_v1_points"
RUN_SUITE_NAME = "truerail_v1_runs"
#: Unexpected values quoted per failed expectation.
_N_EXAMPLES = 3
#: Largest finite float64: ``between(-_FMAX, _FMAX)`` refuses +-inf (NaN is null to GX and is
#: caught by the not-null expectations).
_FMAX = float(np.finfo(np.float64).max)


@dataclass
class SuiteResult:
    """Outcome of :func:`run_suite`.

    Attributes
    ----------
    success : bool
        True when every critical expectation of both suites passed.
    failures : list of str
        One line per failed critical expectation: expectation type, column, count and a few
        unexpected values (with their rows or runs).
    n_rows : int
        Points validated.
    statistics : dict
        ``evaluated_expectations``, ``successful_expectations``, ``unsuccessful_expectations``,
        ``n_runs``, ``success_percent``.
    warnings : list of str
        Failed ``warning``-severity expectations (same format as failures).
    """

    success: bool
    failures: list[str]
    n_rows: int
    statistics: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


_lock = threading.Lock()
#: GX contexts are not documented as thread-safe: runs from several threads take turns.
_run_lock = threading.Lock()
_cache: dict[str, Any] = {}


def _point_expectations(gxe) -> list:
    required = [f.name for f in v1.POINT_SCHEMA if not f.nullable]
    test_axis = [("straightness", a) for a in v1.STRAIGHTNESS_AXES] + [
        ("diagonal", a) for a in v1.DIAGONAL_AXES
    ]
    axis_direction = [
        (a, d) for a in v1.STRAIGHTNESS_AXES for d in v1.STRAIGHTNESS_DIRECTIONS if d != a
    ] + [(a, d) for a in v1.DIAGONAL_AXES for d in v1.DIAGONAL_DIRECTIONS]
    vocab = {
        "test": v1.TESTS, "axis": v1.AXES, "direction": v1.DIRECTIONS,
        "travel": v1.TRAVELS, "condition": v1.CONDITIONS,
    }
    tlo, thi = v1.TEMPERATURE_RANGE_C
    ex = [gxe.ExpectColumnValuesToNotBeNull(column=c) for c in required]
    ex += [gxe.ExpectColumnValuesToMatchRegex(column=c, regex=v1.ID_PATTERN) for c in v1.ID_COLUMNS]
    ex += [gxe.ExpectColumnValuesToBeInSet(column=c, value_set=list(s)) for c, s in vocab.items()]
    # Pair rules on derived "A/B" columns: GX's column-pair expectation iterates rows in Python
    # (about 1 ms per row), in-set on one column is vectorised.
    ex += [
        gxe.ExpectColumnValuesToBeInSet(
            column="test_axis", value_set=[f"{t}/{a}" for t, a in test_axis]),
        gxe.ExpectColumnValuesToBeInSet(
            column="axis_direction", value_set=[f"{a}/{d}" for a, d in axis_direction]),
        gxe.ExpectColumnValuesToBeBetween(
            column="error_um", min_value=-v1.MAX_ABS_ERROR_UM, max_value=v1.MAX_ABS_ERROR_UM,
            strict_min=True, strict_max=True),
        gxe.ExpectColumnValuesToBeBetween(
            column="temperature_c", min_value=tlo, max_value=thi, strict_min=True,
            strict_max=True),
        gxe.ExpectCompoundColumnsToBeUnique(
            column_list=["machine_id", "run_id", "travel", "x_mm", "y_mm", "z_mm", "measured_at"]),
    ]
    ex += [
        gxe.ExpectColumnValuesToBeBetween(column=c, min_value=-_FMAX, max_value=_FMAX)
        for c in v1.POSITION_COLUMNS + ("error_um",)
    ]
    return ex


def _run_expectations(gxe) -> list:
    tol = v1.FIXED_AXIS_TOL_MM
    ex = [
        gxe.ExpectColumnValuesToBeBetween(column=c, min_value=1, max_value=1)
        for c in ("n_test", "n_axis", "n_direction")
    ]
    ex += [
        gxe.ExpectColumnValuesToNotBeNull(column="moving_span_min_mm"),
        gxe.ExpectColumnValuesToBeBetween(
            column="moving_span_min_mm", min_value=tol, strict_min=True),
        gxe.ExpectColumnValuesToBeBetween(column="fixed_dev_max_mm", min_value=0.0,
                                          max_value=tol),
        gxe.ExpectColumnValuesToBeBetween(column="line_dev_ratio", min_value=0.0, max_value=1.0),
        gxe.ExpectColumnValuesToBeBetween(
            column="min_pass_points", min_value=v1.MIN_POINTS_PER_PASS),
        gxe.ExpectColumnValuesToBeBetween(
            column="n_travels", min_value=2, max_value=2, severity="warning"),
        gxe.ExpectColumnValuesToBeBetween(
            column="error_span_um", min_value=v1.SUSPECT_MM_SPAN_UM, severity="warning"),
    ]
    return ex


def _setup() -> dict[str, Any]:
    """Build (once) the ephemeral context, both suites and their validation definitions."""
    with _lock:
        if _cache:
            return _cache
        os.environ["GX_ANALYTICS_ENABLED"] = "False"  # before the import: no usage statistics
        import logging

        import great_expectations as gx
        import great_expectations.expectations as gxe
        from great_expectations.data_context.types.base import ProgressBarsConfig

        logging.getLogger("great_expectations").setLevel(logging.ERROR)
        ctx = gx.get_context(mode="ephemeral")
        ctx.variables.progress_bars = ProgressBarsConfig(globally=False, metric_calculations=False)
        ctx.enable_analytics(False)
        source = ctx.data_sources.add_pandas(name="truerail_v1")
        vds = {}
        for name, build in ((POINT_SUITE_NAME, _point_expectations),
                            (RUN_SUITE_NAME, _run_expectations)):
            suite = gx.ExpectationSuite(name=name)
            for e in build(gxe):
                suite.add_expectation(e)
            suite = ctx.suites.add(suite)
            batch_def = source.add_dataframe_asset(name=name).add_batch_definition_whole_dataframe(
                name=f"{name}_batch")
            vd = ctx.validation_definitions.add(
                gx.ValidationDefinition(data=batch_def, suite=suite, name=f"{name}_validation"))
            vds[name] = vd
        _cache.update(context=ctx, validations=vds)
        return _cache


def _py(v: Any) -> Any:
    """numpy scalars -> Python, for readable messages."""
    return v.item() if isinstance(v, np.generic) else v


def _where(entries: list, index_cols: list[str]) -> list:
    """Index entries from GX (dicts with index and value columns) -> rows or 'machine/run'."""
    out = []
    for e in entries:
        if isinstance(e, dict):
            keys = [_py(e.get(c)) for c in index_cols]
            out.append(keys[0] if len(keys) == 1 else "/".join(map(str, keys)))
        else:
            out.append(_py(e))
    return out


def _describe(res, index_cols: list[str], index_label: str) -> str:
    cfg = res.expectation_config
    kw = dict(cfg.kwargs)
    etype = cfg.type
    col = kw.get("column") or kw.get("column_list") or (
        f"{kw.get('column_A')},{kw.get('column_B')}" if "column_A" in kw else None)
    bounds = {k: kw[k] for k in ("min_value", "max_value", "value_set", "regex") if k in kw}
    r = res.result or {}
    count = r.get("unexpected_count")
    vals = [
        {k: _py(x) for k, x in v.items()} if isinstance(v, dict) else _py(v)
        for v in list(r.get("partial_unexpected_list") or [])[:_N_EXAMPLES]
    ]
    where = _where(list(r.get("partial_unexpected_index_list") or [])[:_N_EXAMPLES], index_cols)
    parts = [f"{etype} column={col}"]
    if bounds and "value_set" not in bounds:
        parts.append(", ".join(f"{k}={v!r}" for k, v in bounds.items()))
    if count is not None:
        parts.append(f"{count} unexpected")
    if vals:
        parts.append(f"e.g. {vals!r}")
    if where:
        parts.append(f"at {index_label} {where!r}")
    if "observed_value" in r and not vals:
        parts.append(f"observed {r['observed_value']!r}")
    if res.exception_info and res.exception_info.get("raised_exception"):
        parts.append(f"exception: {res.exception_info.get('exception_message')}")
    return "; ".join(parts)


def _run_one(name: str, df, index_cols: list[str], index_label: str):
    vd = _setup()["validations"][name]
    with _run_lock:
        result = vd.run(
            batch_parameters={"dataframe": df},
            result_format={"result_format": "SUMMARY",
                           "partial_unexpected_count": _N_EXAMPLES,
                           "unexpected_index_column_names": index_cols},
        )
    failures, warnings = [], []
    for res in result.results:
        if res.success:
            continue
        severity = str(getattr(res.expectation_config, "severity", "critical")).lower()
        (warnings if "warning" in severity or "info" in severity else failures).append(
            f"[{name}] " + _describe(res, index_cols, index_label))
    stats = dict(result.statistics)
    return failures, warnings, stats


def run_suite(table: pa.Table) -> SuiteResult:
    """Validate a v1 point table with the Great Expectations suites.

    Parameters
    ----------
    table : pa.Table
        A ``POINT_SCHEMA`` table (or one :func:`schemas.coerce.coerce_table` accepts).

    Returns
    -------
    SuiteResult
        ``success`` False when any critical expectation fails; ``failures`` name expectation,
        column, count and examples with their 1-based rows (points) or runs.
    """
    from .coerce import coerce_table
    from .errors import FormatError
    from .rules import run_summary

    n_rows = table.num_rows
    try:
        t = table if table.schema == v1.POINT_SCHEMA else coerce_table(table, "<table>")
    except FormatError as err:
        return SuiteResult(False, [f"[coercion] {err}"], n_rows,
                           {"evaluated_expectations": 0, "n_runs": None})
    points = t.append_column(
        "test_axis", pc.binary_join_element_wise(t.column("test"), t.column("axis"), "/")
    ).append_column(
        "axis_direction", pc.binary_join_element_wise(t.column("axis"), t.column("direction"), "/")
    ).to_pandas()
    points["row"] = np.arange(1, n_rows + 1)
    f1, w1, s1 = _run_one(POINT_SUITE_NAME, points, ["row"], "rows")
    runs = run_summary(t).to_pandas()
    f2, w2, s2 = _run_one(RUN_SUITE_NAME, runs, ["machine_id", "run_id"], "runs")
    stats = {
        k: int(s1.get(k, 0) or 0) + int(s2.get(k, 0) or 0)
        for k in ("evaluated_expectations", "successful_expectations",
                  "unsuccessful_expectations")
    }
    stats["success_percent"] = (
        100.0 * stats["successful_expectations"] / stats["evaluated_expectations"]
        if stats["evaluated_expectations"] else None)
    stats["n_runs"] = len(runs)
    return SuiteResult(success=not (f1 or f2), failures=f1 + f2, n_rows=n_rows,
                       statistics=stats, warnings=w1 + w2)
