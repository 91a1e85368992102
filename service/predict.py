"""``truerail predict``: the model's predicted error at given points."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from fitting.spatial import travel_by_axis_mm
from schemas.query_points import read_query_points
from warehouse.ingest import write_atomic_bytes


def load_spatial_model(wh, machine_id: str, version: int | None = None):
    """The registered model (latest, or ``version``) of ``machine_id`` as a ``SpatialModel``,
    with the diagnosis's effect terms (``truerail diagnose --apply``) registered to read it."""
    import diagnosis.terms  # noqa: F401  (registers the effect terms with fitting.TERMS)
    from fitting import SpatialModel

    record = wh.load_model(machine_id, version)
    return SpatialModel.from_dict(record["model"]), record


def predict_table(model, points: pa.Table) -> pa.Table:
    """``points`` (from :func:`read_query_points`) plus ``dx_um, dy_um, dz_um``.

    Rows without ``travel`` get the mean of the forward and reverse predictions (contracts §3).
    The correction a controller applies is the negative of the predicted error.
    """
    col = lambda name: points.column(name).to_numpy(zero_copy_only=False)  # noqa: E731
    xyz = [np.asarray(col(c), float) for c in ("x_mm", "y_mm", "z_mm")]
    temperature = np.asarray(col("temperature_c"), float)
    condition = np.asarray(col("condition"), dtype=object)
    travel = np.asarray(points.column("travel").to_pylist(), dtype=object)
    missing = np.array([t is None for t in travel], bool)

    def run(rows, travel_values):
        return np.stack(model.predict(*(v[rows] for v in xyz), temperature_c=temperature[rows],
                                      condition=condition[rows], travel=travel_values), axis=1)

    out_um = np.empty((points.num_rows, 3))
    if (~missing).any():
        out_um[~missing] = run(~missing, travel[~missing])
    if missing.any():
        n = int(missing.sum())
        forward = run(missing, np.full(n, "forward", dtype=object))
        reverse = run(missing, np.full(n, "reverse", dtype=object))
        out_um[missing] = 0.5 * (forward + reverse)
    out = points
    for j, name in enumerate(("dx_um", "dy_um", "dz_um")):
        if name in out.column_names:
            out = out.drop_columns([name])
        out = out.append_column(name, pa.array(np.round(out_um[:, j], 4)))
    return out


def _span(v: np.ndarray, unit: str) -> str:
    """``"a unit"`` or ``"a to b unit"`` for the values ``v`` (m,)."""
    lo, hi = float(v.min()), float(v.max())
    return f"{lo:g} {unit}" if lo == hi else f"{lo:g} to {hi:g} {unit}"


def extrapolation_notes(model, record: dict, points: pa.Table) -> list[str]:
    """One line per way the points reach beyond what the model was measured on: positions
    outside an axis' measured travel (where every component of it was measured; beyond, the model
    holds a component's end value, fitting.spatial: a value nobody measured), and temperatures outside those of the runs the
    thermal terms were fitted on (``stats`` of the registered model, temperature_min_c /
    temperature_max_c; the terms extrapolate linearly in temperature). Empty when neither."""
    n = points.num_rows
    notes = []
    for a, (lo, hi) in sorted(travel_by_axis_mm(model.components, common=True).items()):
        p = np.asarray(points.column(f"{a.lower()}_mm").to_numpy(zero_copy_only=False), float)
        tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
        out = (p < lo - tol) | (p > hi + tol)
        if out.any():
            notes.append(f"{int(out.sum())} of {n} points lie outside the measured travel of {a} "
                         f"({lo:g} to {hi:g} mm; they are at {_span(p[out], 'mm')}): "
                         "there the model holds each component's value at the nearest end of its travel")
    stats = record.get("stats") or {}
    t_lo, t_hi = stats.get("temperature_min_c"), stats.get("temperature_max_c")
    thermal = any(getattr(t, "term_name", None) == "thermal" for t in getattr(model, "terms", ()))
    if thermal and t_lo is not None and t_hi is not None:
        t = np.asarray(points.column("temperature_c").to_numpy(zero_copy_only=False), float)
        out = (t < t_lo) | (t > t_hi)
        if out.any():
            notes.append(f"{int(out.sum())} of {n} points are at temperatures outside those measured "
                         f"({t_lo:g} to {t_hi:g} °C; they are at {_span(t[out], '°C')}, 20 °C where none is "
                         "given): the thermal terms extrapolate linearly there")
    return notes


def predict_file(wh, machine_id: str, points_path: str, *, version: int | None = None, out: str | None = None) -> int:
    """Read ``points_path``, predict with the model, write CSV to ``out`` (atomically) or stdout;
    each of :func:`extrapolation_notes` goes to standard error as a ``note:`` line (the rows are
    written all the same: the contract's output).

    Returns the number of rows written.
    """
    points = read_query_points(points_path)
    model, record = load_spatial_model(wh, machine_id, version)
    result = predict_table(model, points)
    for line in extrapolation_notes(model, record, points):
        print(f"note: {line}", file=sys.stderr)
    buf = io.BytesIO()
    pacsv.write_csv(result, buf, pacsv.WriteOptions(quoting_style="needed"))
    data = buf.getvalue()
    if out is None:
        sys.stdout.write(data.decode())
        sys.stdout.flush()
    else:
        write_atomic_bytes(Path(out), data)
    return result.num_rows
