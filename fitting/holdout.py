"""Error before and after compensation on runs the fit did not use (held-out diagonal runs).

A diagonal run moves two or three axes together (ISO 230-6), so it checks the superposition of
components that were fitted from single-axis straightness runs. What a run's ``error_um`` holds
(contracts §1): with ``direction`` X, Y or Z, the deviation along that axis plus an unknown set-up
line ``a + b*s``; with ``direction = path``, the deviation projected on the path plus an unknown
constant. "Before" is that measurement with its nuisance removed (its straightness against the
least-squares line, or its deviation from its mean); "after" is the same for measured minus
predicted error, i.e. what would remain with the model's correction applied.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

AXES = ("X", "Y", "Z")


def _group_index(*keys: np.ndarray) -> tuple[np.ndarray, int]:
    """Dense group index (n,) for the rows' key tuples, and the number of groups."""
    stacked = np.stack([np.asarray(k).astype(str) for k in keys], axis=1)
    _, inverse = np.unique(stacked, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    return inverse, int(inverse.max()) + 1 if inverse.size else 0


def remove_nuisance(values_um: np.ndarray, s_mm: np.ndarray, group: np.ndarray, n_groups: int, with_slope: np.ndarray) -> np.ndarray:
    """Subtract, per group, its least-squares line in ``s`` (or only its mean).

    Parameters
    ----------
    values_um : (n,) values.
    s_mm : (n,) position along the run.
    group : (n,) int group index in ``[0, n_groups)``.
    with_slope : (n_groups,) bool, True to remove a line ``a + b*s``, False for a constant.

    Returns
    -------
    (n,) residual, µm.
    """
    w = np.bincount(group, minlength=n_groups).astype(float)
    s_mean = np.bincount(group, s_mm, n_groups) / w
    v_mean = np.bincount(group, values_um, n_groups) / w
    ds = s_mm - s_mean[group]
    dv = values_um - v_mean[group]
    sxx = np.bincount(group, ds * ds, n_groups)
    sxy = np.bincount(group, ds * dv, n_groups)
    slope = np.where(with_slope & (sxx > 0), sxy / np.where(sxx > 0, sxx, 1.0), 0.0)
    return dv - slope[group] * ds


def _stats(residual_um: np.ndarray, group: np.ndarray, n_groups: int) -> dict[str, float]:
    hi = np.full(n_groups, -np.inf)
    lo = np.full(n_groups, np.inf)
    np.maximum.at(hi, group, residual_um)
    np.minimum.at(lo, group, residual_um)
    pv = hi - lo
    return {
        "rms_um": float(np.sqrt(np.mean(residual_um**2))),
        "max_um": float(np.max(np.abs(residual_um))),
        "pv_um": float(np.max(pv)),
    }


@dataclass(frozen=True)
class RunResiduals:
    """Measured error and model residual of a set of runs, each with its nuisance removed.

    All arrays are (n,) over the selected rows, in their original order.

    Attributes
    ----------
    rows : indices of the selected rows in the caller's columns.
    group : dense run index; ``run_keys[group]`` is the ``(machine_id, run_id)`` of a row.
    s_mm : distance from the run's first point.
    measured_um : ``error_um`` with the run's nuisance (line, or constant for ``path``) removed.
    residual_um : measured minus predicted, with the run's nuisance removed.
    """

    rows: np.ndarray
    group: np.ndarray
    n_groups: int
    run_keys: np.ndarray
    s_mm: np.ndarray
    measured_um: np.ndarray
    residual_um: np.ndarray


def _state(col: Mapping[str, np.ndarray]) -> dict:
    """Machine state for ``predict`` with the contracts §3 defaults."""
    state = {}
    if "temperature_c" in col:
        t = np.asarray(col["temperature_c"], float)
        state["temperature_c"] = np.where(np.isfinite(t), t, 20.0)
    if "condition" in col:
        state["condition"] = np.asarray(col["condition"]).astype(object)
    if "travel" in col:
        state["travel"] = np.asarray(col["travel"]).astype(object)
    return state


#: An axis whose coordinate spans less than this within a pass does not move in it, mm (the
#: format's own tolerance for fixed axes, schemas.v1.FIXED_AXIS_TOL_MM).
MOVING_AXIS_MIN_MM = 0.5


def _trend_sign(rows: np.ndarray, group: np.ndarray, n_groups: int, xyz: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(n_groups, 3): sign of each axis' change with time over the given rows of each run, 0
    where the axis spans less than :data:`MOVING_AXIS_MIN_MM`."""
    g, tt, c = group[rows], t[rows], xyz[rows]
    count = np.bincount(g, minlength=n_groups).astype(float)
    safe = np.where(count > 0, count, 1.0)
    dt = tt - (np.bincount(g, tt, n_groups) / safe)[g]
    out = np.zeros((n_groups, 3))
    for i in range(3):
        dc = c[:, i] - (np.bincount(g, c[:, i], n_groups) / safe)[g]
        lo = np.full(n_groups, np.inf)
        hi = np.full(n_groups, -np.inf)
        np.minimum.at(lo, g, c[:, i])
        np.maximum.at(hi, g, c[:, i])
        moves = (hi - lo) > MOVING_AXIS_MIN_MM
        out[:, i] = np.where(moves, np.sign(np.bincount(g, dt * dc, n_groups)), 0.0)
    return out


def _motion(col: Mapping[str, np.ndarray], group: np.ndarray, n_groups: int, xyz: np.ndarray) -> np.ndarray | None:
    """Direction of motion of each axis at each row, (n, 3) in {-1, 0, +1}, or None.

    ``travel`` says forward or reverse, but on a diagonal from (hi, lo) to (lo, hi) the forward
    pass moves X toward -: each axis' direction comes from how its coordinate changes with time
    within the run's forward pass (or, failing that, the opposite of its reverse pass). None when
    ``travel`` or ``measured_at`` is missing.
    """
    if "travel" not in col or "measured_at" not in col:
        return None
    travel = np.asarray(col["travel"]).astype(str)
    t = np.asarray(col["measured_at"], dtype=float)
    forward, reverse = travel == "forward", travel == "reverse"
    from_forward = _trend_sign(forward, group, n_groups, xyz, t)
    from_reverse = -_trend_sign(reverse, group, n_groups, xyz, t)
    direction = np.where(from_forward != 0, from_forward, from_reverse)
    sign = np.where(forward, 1.0, np.where(reverse, -1.0, 0.0))
    return direction[group] * sign[:, None]


def measurement_residuals(
    columns: Mapping[str, np.ndarray],
    predict: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]],
    rows: np.ndarray | None = None,
) -> RunResiduals:
    """What the model leaves of each run, as the run measured it (contracts §1).

    Parameters
    ----------
    columns : v1 columns as arrays (n,) (``machine_id, run_id, direction, x_mm, y_mm, z_mm,
        error_um`` and optionally ``temperature_c, condition, travel``).
    predict : ``predict(x_mm, y_mm, z_mm, temperature_c=..., condition=..., travel=...)`` ->
        ``(dx_um, dy_um, dz_um)``, e.g. ``SpatialModel.predict``.
    rows : (m,) bool mask or indices of the rows to use (default all).

    The prediction is taken along each row's ``direction``; for ``path`` it is projected on the
    run's unit vector from its first point to its farthest point. The state passed to ``predict``
    includes ``motion`` (n, 3): each axis' direction of motion at the row (see :func:`_motion`).
    """
    n = len(np.asarray(columns["error_um"]))
    idx = np.arange(n) if rows is None else np.arange(n)[rows] if np.asarray(rows).dtype == bool else np.asarray(rows)
    col = {k: np.asarray(v)[idx] for k, v in columns.items()}
    xyz = np.stack([np.asarray(col[c], float) for c in ("x_mm", "y_mm", "z_mm")], axis=1)
    group, n_groups = _group_index(col["machine_id"], col["run_id"])
    keys = np.empty(n_groups, dtype=object)
    keys[group] = list(zip(col["machine_id"].astype(str), col["run_id"].astype(str)))
    direction = col["direction"].astype(str)
    # Position along the run: distance from the run's first point (contracts §1).
    order = np.arange(len(group))
    first_idx = np.full(n_groups, len(group))
    np.minimum.at(first_idx, group, order)
    s_mm = np.linalg.norm(xyz - xyz[first_idx[group]], axis=1)
    # Unit vector of each run's path: from its first point to its farthest point.
    far_idx = np.zeros(n_groups, int)
    smax = np.full(n_groups, -1.0)
    np.maximum.at(smax, group, s_mm)
    far_idx[group[s_mm == smax[group]]] = order[s_mm == smax[group]]
    vec = xyz[far_idx] - xyz[first_idx]
    unit = vec / np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-12)

    state = _state(col)
    motion = _motion(col, group, n_groups, xyz)
    if motion is not None:
        state["motion"] = motion  # effect terms (e.g. reversal) read it instead of ``travel``
    dxyz = np.stack(predict(xyz[:, 0], xyz[:, 1], xyz[:, 2], **state), axis=1)
    predicted = np.empty(len(group))
    for i, axis in enumerate(AXES):
        m = direction == axis
        predicted[m] = dxyz[m, i]
    m = direction == "path"
    predicted[m] = np.einsum("ij,ij->i", dxyz[m], unit[group[m]])

    is_path_run = np.zeros(n_groups, bool)
    is_path_run[group[direction == "path"]] = True
    measured = np.asarray(col["error_um"], float)
    return RunResiduals(
        rows=idx,
        group=group,
        n_groups=n_groups,
        run_keys=keys,
        s_mm=s_mm,
        measured_um=remove_nuisance(measured, s_mm, group, n_groups, ~is_path_run),
        residual_um=remove_nuisance(measured - predicted, s_mm, group, n_groups, ~is_path_run),
    )


def diagonal_holdout(
    columns: Mapping[str, np.ndarray],
    predict: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> dict[str, float] | None:
    """Error of the diagonal runs in ``columns`` before and after the model's correction.

    Parameters are those of :func:`measurement_residuals`; only rows with ``test == 'diagonal'``
    are used (the fit uses the straightness runs only).

    Returns
    -------
    dict or None
        ``holdout_n_runs``, ``holdout_n_points`` and, for ``before`` and ``after``,
        ``holdout_{before,after}_{rms,max,pv}_um`` (RMS and max |.| over all points, largest
        per-run peak-to-valley). None when there is no diagonal run.
    """
    keep = np.asarray(columns["test"]).astype(str) == "diagonal"
    if not keep.any():
        return None
    r = measurement_residuals(columns, predict, keep)
    out = {"holdout_n_runs": float(r.n_groups), "holdout_n_points": float(len(r.group))}
    for name, res in (("before", r.measured_um), ("after", r.residual_um)):
        for k, v in _stats(res, r.group, r.n_groups).items():
            out[f"holdout_{name}_{k}"] = v
    return out
