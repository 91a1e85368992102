"""Every v1 validation rule, vectorised over a ``POINT_SCHEMA`` table.

:func:`check_table` runs the cell-level rules (finite numbers, ids, vocabularies, axis/direction
consistency, ranges) and the run-level rules (one test/axis/direction per run, moving and fixed
axes, diagonal collinearity, duplicate points, points per pass, both travel directions) with
numpy/pyarrow compute on whole columns. Python only runs once an error is known, to format it.

The first broken rule (in :data:`schemas.errors.RULES` order) raises :class:`FormatError` naming
its first offending row; warnings are returned as strings ending in ``[rule <id>]``.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from . import v1
from .coerce import coerce_table, first_null_row
from .errors import RULES, FormatError

__all__ = ["validate_table", "check_table", "run_summary", "RUN_SUMMARY_COLUMNS", "RULES"]

_AXIS_LETTERS = ("X", "Y", "Z")
#: axis value -> which of X, Y, Z move, shape (3,) bool.
_MOVES = {a: np.array([c in a for c in _AXIS_LETTERS]) for a in v1.AXES}


def validate_table(table: pa.Table, path: str = "<table>") -> list[str]:
    """Apply every v1 rule to ``table``; return the warnings, raise on the first broken rule.

    Parameters
    ----------
    table : pa.Table
        A ``POINT_SCHEMA`` table or anything :func:`schemas.coerce.coerce_table` accepts
        (other string/number/timestamp flavours, optional columns absent).
    path : str
        Label used in messages (a file name, or e.g. ``"<simulator M01>"``).

    Returns
    -------
    list of str
        Warnings (one-pass runs, dropped columns, suspiciously small error spans).

    Raises
    ------
    FormatError
        With ``path, row, column, value, rule`` of the first offence.
    """
    warnings: list[str] = []
    t = coerce_table(table, path, warnings)
    warnings.extend(check_table(t, path))
    return warnings


# --------------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------------


def _np(arr: pa.Array) -> np.ndarray:
    return arr.to_numpy(zero_copy_only=False)


def _first(mask: np.ndarray) -> tuple[int, int] | None:
    """(first index, count) of True in ``mask``, or None."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return None
    return int(idx[0]), int(idx.size)


def _more(count: int, what: str = "rows") -> str:
    return f"; first of {count} offending {what}" if count > 1 else ""


def _hint_vocab(value: object, allowed: tuple[str, ...]) -> str:
    if isinstance(value, str):
        key = value.strip().lower()
        for a in allowed:
            if a.lower() == key:
                return f"; did you mean {a!r}?"
    return ""


def _col(table: pa.Table, name: str) -> pa.Array:
    c = table.column(name)
    return c.combine_chunks() if isinstance(c, pa.ChunkedArray) else c


# --------------------------------------------------------------------------------------------------
# the rules
# --------------------------------------------------------------------------------------------------


def check_table(table: pa.Table, path: str = "<table>") -> list[str]:
    """Check a table that already has exactly ``POINT_SCHEMA``; return warnings.

    Raises :class:`FormatError` on the first broken rule. Cost: O(n log n) vectorised work
    (a few sorts by run), independent of the number of runs.
    """
    if table.schema != v1.POINT_SCHEMA:
        table = coerce_table(table, path)
    n = table.num_rows
    if n == 0:
        raise FormatError(path, None, None, "no data rows", None, rule="empty_file")
    cols = {name: _col(table, name) for name in v1.COLUMNS}

    # -- missing values (tables from other code may carry nulls in non-nullable fields) --------
    for f in v1.POINT_SCHEMA:
        if not f.nullable:
            row = first_null_row(cols[f.name])
            if row is not None:
                raise FormatError(
                    path, row, f.name, f"empty cell in required column {f.name}", None,
                    rule="missing_value",
                )

    # -- finite numbers ------------------------------------------------------------------------
    num = {c: _np(cols[c]).astype(np.float64, copy=False) for c in v1.FLOAT_COLUMNS}
    t_valid = _np(cols["temperature_c"].is_valid())
    for c in v1.FLOAT_COLUMNS:
        bad = ~np.isfinite(num[c])
        if c == "temperature_c":
            bad &= t_valid
        hit = _first(bad)
        if hit:
            i, k = hit
            raise FormatError(
                path, i + 1, c, f"not a finite number (NaN and inf are refused){_more(k)}",
                float(num[c][i]), rule="finite",
            )

    # -- identifiers ---------------------------------------------------------------------------
    for c in v1.ID_COLUMNS:
        ok = pc.match_substring_regex(cols[c], v1.ID_PATTERN)
        if not pc.all(ok).as_py():
            bad = _np(pc.invert(ok))
            i, k = _first(bad)
            raise FormatError(
                path, i + 1, c,
                f"{c} must match {v1.ID_PATTERN} (letters, digits, '_', '.', '-'; 1 to 64 "
                f"characters, starting with a letter or digit){_more(k)}",
                cols[c][i].as_py(), rule="id_pattern",
            )

    # -- vocabularies --------------------------------------------------------------------------
    vocab = {
        "test": v1.TESTS, "axis": v1.AXES, "direction": v1.DIRECTIONS,
        "travel": v1.TRAVELS, "condition": v1.CONDITIONS,
    }
    codes: dict[str, np.ndarray] = {}
    for c, allowed in vocab.items():
        idx = pc.index_in(cols[c], value_set=pa.array(allowed, pa.string()))
        if idx.null_count:
            i = pc.index(idx.is_null(), True).as_py()
            value = cols[c][i].as_py()
            raise FormatError(
                path, i + 1, c,
                f"{c} must be one of {', '.join(allowed)}{_hint_vocab(value, allowed)}"
                f"{_more(idx.null_count)}",
                value, rule="vocabulary",
            )
        codes[c] = _np(idx).astype(np.int64)

    test = codes["test"]
    axis = np.asarray(v1.AXES, dtype=object)[codes["axis"]]
    direction = np.asarray(v1.DIRECTIONS, dtype=object)[codes["direction"]]
    is_diag = test == v1.TESTS.index("diagonal")
    axis_code = codes["axis"]
    n_str = len(v1.STRAIGHTNESS_AXES)
    bad = np.where(is_diag, axis_code < n_str, axis_code >= n_str)
    hit = _first(bad)
    if hit:
        i, k = hit
        t_name = v1.TESTS[test[i]]
        allowed = v1.DIAGONAL_AXES if is_diag[i] else v1.STRAIGHTNESS_AXES
        raise FormatError(
            path, i + 1, "axis",
            f"a {t_name} test moves axis {' or '.join(allowed)}{_more(k)}",
            axis[i], rule="axis_for_test",
        )
    path_code = v1.DIRECTIONS.index("path")
    hit = _first(~is_diag & (codes["direction"] == path_code))
    if hit:
        i, k = hit
        raise FormatError(
            path, i + 1, "direction",
            f"direction 'path' (along the path) is only for diagonal tests; a straightness "
            f"test measures X, Y or Z across the moving axis{_more(k)}",
            "path", rule="path_only_diagonal",
        )
    hit = _first(~is_diag & (direction == axis))
    if hit:
        i, k = hit
        raise FormatError(
            path, i + 1, "direction",
            f"straightness of axis {axis[i]} is measured across it, so direction must differ "
            f"from the moving axis (a deviation along {axis[i]} is a positioning error){_more(k)}",
            direction[i], rule="direction_is_axis",
        )

    # -- ranges ----------------------------------------------------------------------------
    e = num["error_um"]
    big = np.abs(e) >= v1.MAX_ABS_ERROR_UM
    hit = _first(big)
    if hit:
        i, k = hit
        raise FormatError(
            path, i + 1, "error_um",
            _error_range_text(e[i], num, i) + _more(k), float(e[i]), rule="error_range",
        )
    tlo, thi = v1.TEMPERATURE_RANGE_C
    temp = num["temperature_c"]
    with np.errstate(invalid="ignore"):
        bad_t = t_valid & ~((temp > tlo) & (temp < thi))
    hit = _first(bad_t)
    if hit:
        i, k = hit
        raise FormatError(
            path, i + 1, "temperature_c",
            _temperature_text(temp[i]) + _more(k), float(temp[i]), rule="temperature_range",
        )

    # -- run-level rules -------------------------------------------------------------------
    return _check_runs(path, cols, num, codes, is_diag, t_valid)


def _error_range_text(value: float, num: dict[str, np.ndarray], i: int) -> str:
    a = abs(value)
    base = (
        f"|error_um| must be < {v1.MAX_ABS_ERROR_UM:g} um (deviations of real machines are "
        f"tens to hundreds of um)"
    )
    pos = np.concatenate([num[c] for c in v1.POSITION_COLUMNS])
    envelope_mm = float(np.max(np.abs(pos)))
    equals = [c for c in v1.POSITION_COLUMNS if np.isclose(num[c][i], value, rtol=1e-9, atol=1e-9)]
    if equals or a <= 1.05 * envelope_mm:
        same = f"; it equals {equals[0]} of the row" if equals else ""
        hint = (
            f": looks like mm, expected um (the value is a plausible length in mm within the "
            f"machine's {envelope_mm:g} mm coordinate range{same}; was a position or a length "
            f"in mm written to error_um?)"
        )
        if a / 1000.0 < v1.MAX_ABS_ERROR_UM:
            hint += f"; or, if it is in nm, it is {a / 1000.0:g} um"
        return base + hint
    if a / 1000.0 < v1.MAX_ABS_ERROR_UM:
        return base + f"; looks like nm, expected um ({value / 1000.0:g} um?)"
    return base


def _temperature_text(t: float) -> str:
    lo, hi = v1.TEMPERATURE_RANGE_C
    base = f"temperature_c must lie in ({lo:g}, {hi:g}) degC (machine structure temperature)"
    if 250.0 < t < 350.0:
        return base + f"; looks like kelvin, expected degC ({t - 273.15:.2f} degC?)"
    if 14.0 <= t <= 140.0:
        return base + f"; looks like Fahrenheit, expected degC ({(t - 32.0) / 1.8:.2f} degC?)"
    return base


def _run_index(cols: dict[str, pa.Array]):
    """Run of each row: (machine_id, run_id) -> 0..n_runs-1 in order of first appearance.

    Returns ``inv`` (n,) run per row, ``first_idx`` (n_runs,) first row of each run,
    ``counts`` (n_runs,) rows per run and ``starts`` (n_runs,) offsets of each run in a
    run-sorted order (as produced by ``np.lexsort((values, inv))``).
    """
    m_enc = pc.dictionary_encode(cols["machine_id"])
    r_enc = pc.dictionary_encode(cols["run_id"])
    m = _np(pc.fill_null(m_enc.indices, -1)).astype(np.int64) + 1
    r = _np(pc.fill_null(r_enc.indices, -1)).astype(np.int64) + 1
    key = m * (len(r_enc.dictionary) + 1) + r
    _, first_idx, inv = np.unique(key, return_index=True, return_inverse=True)
    order_runs = np.argsort(first_idx, kind="stable")
    rank = np.empty_like(order_runs)
    rank[order_runs] = np.arange(order_runs.size)
    inv = rank[inv.reshape(-1)]
    first_idx = first_idx[order_runs]
    counts = np.bincount(inv, minlength=first_idx.size)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    return inv, first_idx, counts, starts


def _group_stats(values: np.ndarray, inv: np.ndarray, counts: np.ndarray, starts: np.ndarray):
    """Per-run (min, max, median) of ``values`` (n,), each (n_runs,), by one lexsort."""
    srt = values[np.lexsort((values, inv))]
    lo = srt[starts]
    hi = srt[starts + counts - 1]
    med = 0.5 * (srt[starts + (counts - 1) // 2] + srt[starts + counts // 2])
    return lo, hi, med


def principal_line(P: np.ndarray, inv: np.ndarray, counts: np.ndarray, starts: np.ndarray):
    """Distance of each point from its run's principal (least-squares) line: ingest's check of a
    diagonal run, and the line diagnose takes its readings on (diagnosis.data._diagonals_at_targets).

    Parameters
    ----------
    P : (n, 3) float, mm
        Positions.
    inv, counts, starts : from :func:`_run_index` (or any run index of the rows with the same
        meaning: ``starts`` the offsets of each run in a run-sorted order).

    Returns
    -------
    d : (n,) float, mm
        Perpendicular distance ``|(p - c) - ((p - c).u) u|`` with ``c`` the run's centroid and
        ``u`` the unit eigenvector of the run's 3x3 scatter matrix with the largest eigenvalue.
    perp : (n, 3) float, mm
        The perpendicular vectors.
    length : (n_runs,) float, mm
        Each run's extent along ``u``.
    s : (n,) float, mm
        Each point's coordinate along ``u`` from the centroid.
    u : (n_runs, 3) float
        Each run's unit direction.
    """
    n_runs = counts.size
    c = np.stack([np.bincount(inv, weights=P[:, a], minlength=n_runs) for a in range(3)], 1)
    c /= counts[:, None]
    Q = P - c[inv]
    S = np.empty((n_runs, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            S[:, a, b] = S[:, b, a] = np.bincount(inv, weights=Q[:, a] * Q[:, b], minlength=n_runs)
    _, vec = np.linalg.eigh(S)
    u = vec[:, :, -1]  # eigenvalues ascending: last column is the principal direction
    s = np.einsum("ij,ij->i", Q, u[inv])
    perp = Q - s[:, None] * u[inv]
    d = np.sqrt(np.einsum("ij,ij->i", perp, perp))
    lo, hi, _ = _group_stats(s, inv, counts, starts)
    return d, perp, hi - lo, s, u


def _check_runs(
    path: str,
    cols: dict[str, pa.Array],
    num: dict[str, np.ndarray],
    codes: dict[str, np.ndarray],
    is_diag: np.ndarray,
    t_valid: np.ndarray,
) -> list[str]:
    warnings: list[str] = []
    n = len(is_diag)
    tol = v1.FIXED_AXIS_TOL_MM

    inv, first_idx, counts, starts = _run_index(cols)
    n_runs = first_idx.size
    machines = cols["machine_id"]
    runs = cols["run_id"]

    def label(run: int) -> str:
        j = int(first_idx[run])
        return f"run {runs[j].as_py()!r} of machine {machines[j].as_py()!r}"

    # one test / axis / direction per run
    for c in ("test", "axis", "direction"):
        code = codes[c]
        hit = _first(code != code[first_idx][inv])
        if hit:
            i, k = hit
            run = int(inv[i])
            j = int(first_idx[run])
            raise FormatError(
                path, i + 1, c,
                f"{label(run)} mixes {c} values: {cols[c][j].as_py()!r} from row {j + 1}; "
                f"one {c} per run (machine_id, run_id){_more(k)}",
                cols[c][i].as_py(), rule="run_consistency",
            )

    run_axis = np.asarray(v1.AXES, dtype=object)[codes["axis"][first_idx]]
    run_diag = is_diag[first_idx]
    moves = np.stack([_MOVES[a] for a in run_axis])  # (n_runs, 3)

    P = np.column_stack([num[c] for c in v1.POSITION_COLUMNS])  # (n, 3) mm
    med = np.empty((n_runs, 3))
    span = np.empty((n_runs, 3))
    for a in range(3):
        lo, hi, med[:, a] = _group_stats(P[:, a], inv, counts, starts)
        span[:, a] = hi - lo

    # named axes must move
    still = moves & (span <= tol)
    hit = _first(still.any(axis=1))
    if hit:
        run, k = hit
        a = int(np.flatnonzero(still[run])[0])
        col = v1.POSITION_COLUMNS[a]
        raise FormatError(
            path, int(first_idx[run]) + 1, col,
            f"{label(run)} ({'diagonal' if run_diag[run] else 'straightness'}, axis "
            f"{run_axis[run]}): axis {_AXIS_LETTERS[a]} should move but {col} spans only "
            f"{span[run, a]:.4g} mm (needs > {tol:g} mm){_more(k, 'runs')}",
            float(P[first_idx[run], a]), rule="moving_axes",
        )

    # axes not named must stay fixed
    dev = np.abs(P - med[inv])  # (n, 3) mm
    fixed_bad = (~moves[inv]) & (dev > tol)
    hit = _first(fixed_bad.any(axis=1))
    if hit:
        i, k = hit
        run = int(inv[i])
        a = int(np.flatnonzero(fixed_bad[i])[0])
        col = v1.POSITION_COLUMNS[a]
        raise FormatError(
            path, i + 1, col,
            f"{label(run)} ({'diagonal' if run_diag[run] else 'straightness'}, axis "
            f"{run_axis[run]}): axis {_AXIS_LETTERS[a]} should stay fixed but {col} is "
            f"{dev[i, a]:.4g} mm from the run's median {med[run, a]:.6g} mm (allowed "
            f"{tol:g} mm; spans {span[run, a]:.4g} mm){_more(k)}",
            float(P[i, a]), rule="fixed_axes",
        )

    # diagonal runs: one straight line
    if run_diag.any():
        _check_collinear(path, P, inv, counts, starts, first_idx, run_diag, label)

    # duplicate points: same run, travel, position and time (a point recorded twice; the same
    # target at another time is a repeated pass, ISO 230-2's bidirectional cycles in one set-up)
    trav = codes["travel"]
    t_us = _np(cols["measured_at"].cast(pa.int64())).astype(np.float64)
    order = np.lexsort((t_us, P[:, 2], P[:, 1], P[:, 0], trav, inv))
    ks = np.column_stack([inv[order], trav[order], P[order], t_us[order]])
    same = np.all(ks[1:] == ks[:-1], axis=1)
    if same.any():
        later = order[1:][same]
        earlier = order[:-1][same]
        j = int(np.argmin(later))
        i, prev = int(later[j]), int(earlier[j])
        run = int(inv[i])
        a = int(np.flatnonzero(moves[run])[0])
        col = v1.POSITION_COLUMNS[a]
        raise FormatError(
            path, i + 1, col,
            f"{label(run)}: duplicate point, same travel ({v1.TRAVELS[trav[i]]}), position "
            f"({P[i, 0]:g}, {P[i, 1]:g}, {P[i, 2]:g}) mm and measured_at as row {prev + 1}"
            f"{_more(int(same.sum()), 'rows')}: one point recorded twice (a repeated pass is "
            "taken at another time)",
            float(P[i, a]), rule="duplicate_point",
        )

    # points per pass, both passes present
    pcount = np.bincount(inv * 2 + trav, minlength=2 * n_runs).reshape(n_runs, 2)
    short = (pcount > 0) & (pcount < v1.MIN_POINTS_PER_PASS)
    if short.any():
        pass_first = np.full(2 * n_runs, n, dtype=np.int64)
        np.minimum.at(pass_first, inv * 2 + trav, np.arange(n))
        rows = np.where(short.ravel(), pass_first, n)
        pcode = int(np.argmin(rows))
        run, tr = divmod(pcode, 2)
        i = int(rows[pcode])
        raise FormatError(
            path, i + 1, "travel",
            f"{label(run)}: the {v1.TRAVELS[tr]} pass has {pcount[run, tr]} points; at least "
            f"{v1.MIN_POINTS_PER_PASS} per pass are needed (ISO 230-2 minimum; the reference "
            f"line alone takes two){_more(int(short.sum()), 'passes')}",
            v1.TRAVELS[tr], rule="min_points",
        )
    for run in np.flatnonzero((pcount == 0).any(axis=1)):
        have = v1.TRAVELS[int(np.argmax(pcount[run]))]
        lack = v1.TRAVELS[1 - int(np.argmax(pcount[run]))]
        warnings.append(
            f"{path}: row {int(first_idx[run]) + 1}: {label(int(run))} has only a {have} pass "
            f"(no {lack}); reversal cannot be estimated for it [rule both_travels]"
        )

    # a pass whose points share one measured_at (a tool that stamps the run, not the reading):
    # the file's row order stands in for the order of measurement
    warnings.extend(_untimed_pass_warnings(path, t_us, inv * 2 + trav, pcount.ravel(), label))

    # temperature_c blank on some of a run's rows (a sensor's dropouts): the file lands, and the
    # engineer learns which readings the diagnosis fills in from the run's own either side
    warnings.extend(_temperature_gap_warnings(path, t_valid, inv, counts, label))

    # a run partly 'cutting' and partly 'no_load' (or blank): one set-up is measured under one
    # condition, and a condition written on a run's first rows only leaves the rest no_load
    warnings.extend(_condition_mix_warnings(path, codes["condition"] == v1.CONDITIONS.index("cutting"), inv,
                                            first_idx, counts, label))

    # isolated reading errors: the file lands, and the engineer learns where the fits will not look
    warnings.extend(_reading_error_warnings(path, P, num["error_um"], inv, counts, starts, trav, t_us,
                                            codes["direction"] == v1.DIRECTIONS.index("path"), label))

    # error spans too small for um
    e = num["error_um"]
    elo, ehi, _ = _group_stats(e, inv, counts, starts)
    espan = ehi - elo
    for run in np.flatnonzero(espan < v1.SUSPECT_MM_SPAN_UM):
        warnings.append(
            f"{path}: row {int(first_idx[run]) + 1}: {label(int(run))}: error_um spans only "
            f"{espan[run]:.3g} um over {counts[run]} points: looks like mm, expected um? "
            f"[rule suspect_mm]"
        )
    return warnings


def _untimed_pass_warnings(path, t_us, key, size, label) -> list[str]:
    """One warning for the passes (a run's rows of one travel) of two or more points that all
    share one measured_at: nothing but the file's row order then says in which order they were
    taken, and that order gives the pass its direction of motion (each axis' reversal, a
    diagonal's path direction) and its first point (the set-up line's s). ``t_us`` (n,) time,
    ``key`` (n,) each row's pass (run * 2 + travel code), ``size`` (2R,) points per pass."""
    lo, hi = np.full(size.size, np.inf), np.full(size.size, -np.inf)
    np.minimum.at(lo, key, t_us)
    np.maximum.at(hi, key, t_us)
    flat = np.flatnonzero((size >= 2) & (hi == lo))
    if not flat.size:
        return []
    i = int(np.argmax(np.isin(key, flat)))
    run, tr = divmod(int(key[i]), 2)
    return [f"{path}: row {i + 1}: {label(run)}: the {size[key[i]]} points of its {v1.TRAVELS[tr]} pass share one "
            f"measured_at{_more(int(flat.size), 'passes')}; their order in the file is taken as the order they were "
            "measured in, which gives the pass its direction of motion (reversal, a diagonal's path direction): "
            "a file sorted by position gets it wrong; write each point's own time [rule untimed_pass]"]


def _partly(flag, inv, counts) -> tuple[np.ndarray, np.ndarray]:
    """``(per run (R,) how many rows have flag, the runs (k,) that have it on some rows but not
    all)`` for ``flag`` (n,) bool, ``inv`` (n,) each row's run, ``counts`` (R,) rows per run."""
    have = np.bincount(inv, weights=flag, minlength=counts.size)
    return have, np.flatnonzero((have > 0) & (have < counts))


def _temperature_gap_warnings(path, t_valid, inv, counts, label) -> list[str]:
    """One warning for the runs whose temperature_c is blank on some rows but not all (the column
    is optional, contracts §1: a run with none was measured without a sensor, no warning): the
    first blank row, its run and how many. ``t_valid`` (n,) bool, ``inv`` (n,) each row's run,
    ``counts`` (R,) rows per run."""
    have, gaps = _partly(t_valid, inv, counts)
    if not gaps.size:
        return []
    blank = ~t_valid & np.isin(inv, gaps)
    i = int(np.argmax(blank))
    run = int(inv[i])
    return [f"{path}: row {i + 1}: {label(run)}: temperature_c blank on {int(counts[run] - have[run])} of its "
            f"{int(counts[run])} rows{_more(int(gaps.size), 'runs')}; the diagnosis takes each blank reading from "
            "the run's readings either side in time [rule temperature_gaps]"]


def _condition_mix_warnings(path, cutting, inv, first_idx, counts, label) -> list[str]:
    """One warning for the runs with ``condition`` cutting on some rows and no_load (a blank cell,
    contracts §1) on others: a run is one instrument set-up, taken from one surface under one
    condition, and a tool (or a hand) that writes the condition on a run's first row only leaves
    the rest no_load, so the load shape would be read from a few of its points. The first row whose
    condition differs from its run's first row's, its run and the count. ``cutting`` (n,) bool,
    ``inv`` (n,) each row's run, ``first_idx`` (R,) each run's first row, ``counts`` (R,) rows."""
    cut, mixed = _partly(cutting, inv, counts)
    if not mixed.size:
        return []
    i = int(np.argmax(np.isin(inv, mixed) & (cutting != cutting[first_idx][inv])))
    run = int(inv[i])
    return [f"{path}: row {i + 1}: {label(run)}: condition cutting on {int(cut[run])} of its {int(counts[run])} "
            f"rows and no_load (or blank) on the others{_more(int(mixed.size), 'runs')}; a run is measured under one "
            "condition: if it was written on some rows only, write it on every row (a blank cell is no_load) "
            "[rule condition_mix]"]


#: Reading-error warnings listed one by one per file; beyond, one line counts the rest.
MAX_READING_ERRORS_LISTED = 10


def _reading_error_warnings(path, P, e, inv, counts, starts, trav, t_us, is_path, label) -> list[str]:
    """One warning per reading that disagrees with its run's other passes at the same target
    (:func:`fitting.outliers.screen_outliers`, runs in time order, straightness and lateral runs
    pooled apart from path diagonals): ``fit`` and ``diagnose`` leave such readings out."""
    from fitting.outliers import screen_outliers

    s = principal_line(P, inv, counts, starts)[3]
    order = np.lexsort((np.arange(inv.size), t_us, inv))
    forward = trav[order] == v1.TRAVELS.index("forward")
    sc = screen_outliers(inv[order], s[order], e[order], forward, group=is_path[order].astype(np.int64))
    rows = order[sc.flagged]
    dev, z = sc.deviation_um[sc.flagged], sc.z[sc.flagged]
    out = []
    for i, d, zz in list(zip(rows, dev, z))[:MAX_READING_ERRORS_LISTED]:
        out.append(f"{path}: row {int(i) + 1}: {label(int(inv[i]))} ({v1.TRAVELS[trav[i]]} pass): error_um "
                   f"{e[i]:.4g} is {d:+.3g} um off the run's other passes at this target ({abs(zz):.1f} sd, "
                   f"bound {sc.threshold_z:.1f}): a reading error? fit and diagnose leave it out "
                   "[rule reading_error]")
    if rows.size > MAX_READING_ERRORS_LISTED:
        out.append(f"{path}: {rows.size - MAX_READING_ERRORS_LISTED} more readings like these [rule reading_error]")
    return out


def _check_collinear(path, P, inv, counts, starts, first_idx, run_diag, label) -> None:
    """Diagonal runs: every point within the line tolerance of the run's principal line.

    The line is the least-squares (principal-axis) line through the run's points: centroid
    ``c`` and unit direction ``u`` (largest-eigenvalue eigenvector of the 3x3 scatter matrix).
    Perpendicular distance of point p: ``|(p - c) - ((p - c).u) u|``, mm. Tolerance:
    ``FIXED_AXIS_TOL_MM + DIAGONAL_LINE_TOL_REL * L`` with L the run's extent along u.
    """
    d, perp, length, _, _ = principal_line(P, inv, counts, starts)
    allowed = v1.FIXED_AXIS_TOL_MM + v1.DIAGONAL_LINE_TOL_REL * length
    bad = run_diag[inv] & (d > allowed[inv])
    hit = _first(bad)
    if hit:
        i, k = hit
        run = int(inv[i])
        a = int(np.argmax(np.abs(perp[i])))
        col = v1.POSITION_COLUMNS[a]
        worst = int(np.argmax(np.where(inv == run, d, -1.0)))
        raise FormatError(
            path, i + 1, col,
            f"{label(run)} (diagonal): point ({P[i, 0]:g}, {P[i, 1]:g}, {P[i, 2]:g}) mm is "
            f"{d[i]:.4g} mm off the straight line through the run's points (allowed "
            f"{allowed[run]:.3g} mm for its {length[run]:.4g} mm path; worst {d[worst]:.4g} mm at "
            f"row {worst + 1}); a diagonal run's points lie on one line{_more(k)}",
            float(P[i, a]), rule="diagonal_line",
        )


# --------------------------------------------------------------------------------------------------
# per-run summary (for the Great Expectations suite and for reports)
# --------------------------------------------------------------------------------------------------

#: Columns of :func:`run_summary`, with units.
RUN_SUMMARY_COLUMNS = (
    "machine_id", "run_id", "first_row", "test", "axis", "n_points", "n_test", "n_axis",
    "n_direction", "moving_span_min_mm", "fixed_dev_max_mm", "line_dev_ratio",
    "min_pass_points", "n_travels", "error_span_um",
)


def run_summary(table: pa.Table) -> pa.Table:
    """One row per run (machine_id, run_id) with the quantities the run-level rules bound.

    Works on any ``POINT_SCHEMA`` table, also one that breaks rules (unknown vocabulary gives
    NaN where a quantity is undefined), so that a validation suite can report on it.

    Columns
    -------
    first_row : int, 1-based row of the run's first point.
    test, axis : str, the run's values at its first row.
    n_points : int.
    n_test, n_axis, n_direction : int, distinct values in the run (rule run_consistency: 1).
    moving_span_min_mm : float, mm, smallest max - min over the axes named in ``axis``
        (rule moving_axes: > FIXED_AXIS_TOL_MM); NaN for an unknown axis.
    fixed_dev_max_mm : float, mm, largest distance of a fixed-axis coordinate from the run's
        median (rule fixed_axes: <= FIXED_AXIS_TOL_MM); 0 when no axis is fixed.
    line_dev_ratio : float, largest perpendicular distance from the run's line divided by the
        allowed distance (rule diagonal_line: <= 1); 0 for straightness runs.
    min_pass_points : int, points in the smaller of the passes present (rule min_points).
    n_travels : int, passes present, 1 or 2 (warning both_travels when 1).
    error_span_um : float, µm, max - min of error_um (warning suspect_mm when tiny).
    """
    if table.schema != v1.POINT_SCHEMA:
        table = coerce_table(table, "<table>")
    cols = {name: _col(table, name) for name in v1.COLUMNS}
    inv, first_idx, counts, starts = _run_index(cols)
    n_runs = first_idx.size
    num = {c: _np(pc.fill_null(cols[c], np.nan)).astype(np.float64)
           for c in v1.POSITION_COLUMNS + ("error_um",)}
    P = np.column_stack([num[c] for c in v1.POSITION_COLUMNS])

    def codes_of(c: str, allowed: tuple[str, ...]) -> np.ndarray:
        idx = pc.index_in(cols[c], value_set=pa.array(allowed, pa.string()))
        return _np(pc.fill_null(idx, -1)).astype(np.int64)

    def n_distinct(code: np.ndarray, k: int) -> np.ndarray:
        pairs = np.unique(inv * (k + 2) + (code + 1))
        return np.bincount(pairs // (k + 2), minlength=n_runs)

    c_test = codes_of("test", v1.TESTS)
    c_axis = codes_of("axis", v1.AXES)
    c_dir = codes_of("direction", v1.DIRECTIONS)
    c_trav = codes_of("travel", v1.TRAVELS)
    run_axis = cols["axis"].take(pa.array(first_idx))
    run_test = cols["test"].take(pa.array(first_idx))
    known = c_axis[first_idx] >= 0
    moves = np.zeros((n_runs, 3), dtype=bool)
    moves[known] = np.stack([_MOVES[v1.AXES[a]] for a in c_axis[first_idx][known]]) \
        if known.any() else moves[known]

    med = np.empty((n_runs, 3))
    span = np.empty((n_runs, 3))
    for a in range(3):
        lo, hi, med[:, a] = _group_stats(P[:, a], inv, counts, starts)
        span[:, a] = hi - lo
    with np.errstate(invalid="ignore"):
        moving_min = np.where(moves, span, np.inf).min(axis=1)
    moving_min[~known | ~np.isfinite(moving_min)] = np.nan
    dev = np.where(~moves[inv], np.abs(P - med[inv]), 0.0).max(axis=1)
    fixed_max = np.full(n_runs, -np.inf)
    np.maximum.at(fixed_max, inv, dev)

    ratio = np.zeros(n_runs)
    diag_run = c_test[first_idx] == v1.TESTS.index("diagonal")
    if diag_run.any() and np.isfinite(P).all():
        d, _, length, _, _ = principal_line(P, inv, counts, starts)
        allowed = v1.FIXED_AXIS_TOL_MM + v1.DIAGONAL_LINE_TOL_REL * length
        r = np.zeros(n_runs)
        np.maximum.at(r, inv, d / allowed[inv])
        ratio = np.where(diag_run, r, 0.0)

    pcount = np.bincount(inv * 3 + (c_trav + 1), minlength=3 * n_runs).reshape(n_runs, 3)[:, 1:]
    present = pcount > 0
    min_pass = np.where(present, pcount, np.iinfo(np.int64).max).min(axis=1)
    min_pass[~present.any(axis=1)] = 0
    elo, ehi, _ = _group_stats(num["error_um"], inv, counts, starts)

    return pa.table({
        "machine_id": cols["machine_id"].take(pa.array(first_idx)),
        "run_id": cols["run_id"].take(pa.array(first_idx)),
        "first_row": pa.array(first_idx + 1, pa.int64()),
        "test": run_test,
        "axis": run_axis,
        "n_points": pa.array(counts, pa.int64()),
        "n_test": pa.array(n_distinct(c_test, len(v1.TESTS)), pa.int64()),
        "n_axis": pa.array(n_distinct(c_axis, len(v1.AXES)), pa.int64()),
        "n_direction": pa.array(n_distinct(c_dir, len(v1.DIRECTIONS)), pa.int64()),
        "moving_span_min_mm": pa.array(moving_min, pa.float64()),
        "fixed_dev_max_mm": pa.array(fixed_max, pa.float64()),
        "line_dev_ratio": pa.array(ratio, pa.float64()),
        "min_pass_points": pa.array(min_pass, pa.int64()),
        "n_travels": pa.array(present.sum(axis=1), pa.int64()),
        "error_span_um": pa.array(ehi - elo, pa.float64()),
    })
