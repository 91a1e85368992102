"""Fit every straightness component of one machine from v1 columns (contracts §1).

Pure numerics: the caller (warehouse / pipelines / cli) reads the points and passes the v1
columns as numpy arrays; nothing here opens files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .component import COMPONENTS, ComponentData, ComponentFit, fit_component
from .spatial import SpatialModel

__all__ = ["MachineFit", "fit_machine", "REQUIRED_COLUMNS"]

REQUIRED_COLUMNS = ("machine_id", "run_id", "test", "axis", "direction", "x_mm", "y_mm", "z_mm",
                    "error_um", "travel")
_POS = {"X": "x_mm", "Y": "y_mm", "Z": "z_mm"}
#: The fit whose residual screens runs measured once (:func:`fitting.outliers.isolated_readings`).
SCREEN_METHOD = "lsq"


@dataclass(eq=False)
class MachineFit:
    """Result of :func:`fit_machine`.

    Attributes
    ----------
    machine_id : str
    method : str
    model : SpatialModel
        The superposition model of the fitted components.
    components : dict[str, ComponentFit]
        Same objects as ``model.components``.
    noise_um : float
        Pooled measurement noise over components: ``sqrt(sum w_c s_c^2 / sum w_c)`` with
        ``w_c = n_points - 2 n_runs`` of component c.
    stats : dict[str, float]
        ``n_points, n_runs, n_components, noise_um`` and, per component c,
        ``c.noise_um, c.rms_residual_um, c.max_residual_um, c.straightness_um, c.n_params,
        c.n_points, c.n_runs``.
    run_ids : list[str]
        Straightness runs used, sorted; the ``run_labels`` of a component index this list.
    warnings : list[str]
        Accepted oddities (e.g. a run with one pass only).
    """

    machine_id: str
    method: str
    model: SpatialModel
    components: dict
    noise_um: float
    stats: dict
    run_ids: list
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-serialisable; :meth:`from_dict` restores it exactly."""
        return {
            "machine_id": self.machine_id,
            "method": self.method,
            "model": self.model.to_dict(),
            "noise_um": float(self.noise_um),
            "stats": {k: float(v) for k, v in self.stats.items()},
            "run_ids": list(self.run_ids),
            "warnings": list(self.warnings),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "MachineFit":
        model = SpatialModel.from_dict(d["model"])
        return cls(d["machine_id"], d["method"], model, model.components, float(d["noise_um"]),
                   dict(d["stats"]), list(d["run_ids"]), list(d.get("warnings", [])))


def _col(columns, name, n=None):
    if name not in columns:
        raise ValueError(f"fit_machine: column {name!r} is missing (need {list(REQUIRED_COLUMNS)})")
    a = np.asarray(columns[name])
    if a.ndim != 1 or (n is not None and a.size != n):
        raise ValueError(f"fit_machine: column {name!r} has shape {a.shape}, expected ({n},)")
    return a


def fit_machine(columns: Mapping[str, np.ndarray], method: str = "lsq", *, condition: str | None = None,
                **params) -> MachineFit:
    """Fit the straightness components of one machine.

    Parameters
    ----------
    columns : Mapping[str, ndarray]
        v1 columns (contracts §1) as 1-D arrays of equal length; at least
        :data:`REQUIRED_COLUMNS` (``condition`` too if ``condition`` is given). Rows with
        ``test != 'straightness'`` are ignored.
    method : str
        Fitting method (:data:`fitting.component.METHODS`).
    condition : str, optional
        Use only rows with this ``condition`` (``'no_load'`` / ``'cutting'``); default all.
    **params
        Passed to the method.

    Component ``axis + direction`` (e.g. X moving, Z direction -> ``'XZ'``), position = the
    moving axis' coordinate column, runs = distinct ``run_id`` within the component. A run with
    only one pass (forward or reverse) is accepted, since its line is still estimable, and is
    listed in ``warnings``. Isolated reading errors (a point that disagrees with its run's other
    passes at the same target, :func:`fitting.outliers.screen_outliers`; runs in ``measured_at``
    order when given; in runs measured once, a point off the line through its neighbours in the
    residual of the ``lsq`` fit, :func:`fitting.outliers.isolated_readings`) are left out, each
    named in ``warnings``, their count in ``stats["n_outliers"]``.

    Raises
    ------
    ValueError
        Missing column; more than one machine; no straightness rows; non-finite position or
        error (names the component, the row and the run); a straightness row whose direction
        equals its axis; too few points for the method (names the component and the counts).
    """
    mid = _col(columns, "machine_id").astype(str)
    n = mid.size
    test = _col(columns, "test", n).astype(str)
    sel = np.flatnonzero(test == "straightness")
    if condition is not None:
        cond = _col(columns, "condition", n).astype(str)
        sel = sel[cond[sel] == condition]
    machines = np.unique(mid[sel]) if sel.size else np.unique(mid)
    if machines.size > 1:
        raise ValueError(f"fit_machine: {machines.size} machines in the data ({list(machines[:5])}); "
                         f"fit one machine at a time")
    if sel.size == 0:
        raise ValueError("fit_machine: no straightness rows"
                         + (f" with condition {condition!r}" if condition else ""))
    axis = _col(columns, "axis", n).astype(str)[sel]
    direc = _col(columns, "direction", n).astype(str)[sel]
    run_id = _col(columns, "run_id", n).astype(str)[sel]
    travel = _col(columns, "travel", n).astype(str)[sel]
    err = _col(columns, "error_um", n).astype(float)[sel]
    pos_all = {a: _col(columns, c, n).astype(float)[sel] for a, c in _POS.items()}
    comp = np.char.add(axis.astype("U1"), direc.astype("U1"))
    badname = ~np.isin(comp, COMPONENTS) | (np.char.str_len(axis) != 1) | (np.char.str_len(direc) != 1)
    if np.any(badname):
        i = int(np.flatnonzero(badname)[0])
        raise ValueError(f"fit_machine: row {int(sel[i])}: straightness with axis {axis[i]!r} and "
                         f"direction {direc[i]!r} is not a straightness component {list(COMPONENTS)}")
    keep, outlier_notes, untested = _reading_errors(columns, sel, run_id, axis, err, travel, pos_all)
    if not keep.all():
        sel, axis, direc, run_id, travel, err, comp = (a[keep] for a in (sel, axis, direc, run_id, travel, err, comp))
        pos_all = {a: v[keep] for a, v in pos_all.items()}
    fits, warnings, run_ids = _fit_components(sel, comp, pos_all, err, run_id, travel, method, params)
    # runs measured once at their targets: each reading against its neighbours in the residual
    # of its component's penalised-spline fit (fitting.outliers.isolated_readings; whatever the
    # method: a 7th-order polynomial leaves the form in its residual, which hides them), then the
    # fit without them
    screen_fits = fits
    if untested and method != SCREEN_METHOD:
        try:
            screen_fits = _fit_components(sel, comp, pos_all, err, run_id, travel, SCREEN_METHOD, {})[0]
        except ValueError:  # a component too small for lsq (4 points) that the method fits: its own fit
            pass
    keep, notes = _one_pass_errors(columns, sel, comp, pos_all, err, run_id, travel, screen_fits, untested)
    if notes:
        sel, direc, run_id, travel, err, comp = (a[keep] for a in (sel, direc, run_id, travel, err, comp))
        pos_all = {a: v[keep] for a, v in pos_all.items()}
        outlier_notes = outlier_notes + notes
        fits, warnings, run_ids = _fit_components(sel, comp, pos_all, err, run_id, travel, method, params)
    warnings = list(outlier_notes) + warnings

    model = SpatialModel(fits)
    wsum, s2 = 0.0, 0.0
    stats: dict[str, float] = {}
    for c, f in fits.items():
        w = max(f.stats["n_points"] - 2 * f.stats["n_runs"], 1)
        if np.isfinite(f.noise_um):
            wsum += w
            s2 += w * f.noise_um**2
        for k in ("noise_um",):
            stats[f"{c}.{k}"] = float(f.noise_um)
        for k in ("rms_residual_um", "max_residual_um", "straightness_um", "n_params", "n_points", "n_runs"):
            stats[f"{c}.{k}"] = float(f.stats[k])
    noise = float(np.sqrt(s2 / wsum)) if wsum else float("nan")
    used_runs = sorted({run_ids[int(l)] for f in fits.values() for l in f.run_labels})
    stats.update({"n_points": float(sum(f.stats["n_points"] for f in fits.values())),
                  "n_runs": float(len(used_runs)), "n_components": float(len(fits)), "noise_um": noise,
                  "n_outliers": float(len(outlier_notes))})
    return MachineFit(str(machines[0]), method, model, model.components, noise, stats, run_ids, warnings)


def _fit_components(sel, comp, pos_all, err, run_id, travel, method, params):
    """``(fits {component: ComponentFit}, warnings, run_ids)`` of the straightness rows given."""
    run_ids = sorted(set(run_id.tolist()))
    run_index = {r: i for i, r in enumerate(run_ids)}
    run_num = np.array([run_index[r] for r in run_id], dtype=np.int64)

    data: dict[str, ComponentData] = {}
    for c in COMPONENTS:
        idx = np.flatnonzero(comp == c)
        if idx.size == 0:
            continue
        p = pos_all[c[0]][idx]
        e = err[idx]
        for label, arr in (("error_um", e), (_POS[c[0]], p)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                j = idx[bad[0]]
                raise ValueError(f"fit_machine: component {c}: {label} is {float(arr[bad[0]])!r} at row "
                                 f"{int(sel[j])} (run {str(run_id[j])!r}); {bad.size} non-finite points")
        data[c] = ComponentData(p, e, run_num[idx], travel[idx] == "forward", name=c)
    fits = {c: fit_component(d, method, **params) for c, d in data.items()}
    if method == "lsq" and not {"lam", "known_noise_um"} & set(params):
        sigma, weak = _machine_noise_um(fits)
        for c in weak if sigma is not None else ():
            fits[c] = fit_component(data[c], method, **params, known_noise_um=sigma)
    warnings: list[str] = []
    for f in fits.values():
        # name runs by run_id in warnings
        w = [s for s in f.stats.get("warnings", [])]
        for k, lab in enumerate(f.run_labels):
            w = [s.replace(f"run {int(lab)} ", f"run {str(run_ids[lab])!r} ") for s in w]
        f.stats["warnings"] = w
        warnings.extend(w)
    return fits, warnings, run_ids


#: Degrees of freedom a component's own readings must give its noise for GCV to set its
#: smoothing (:func:`_machine_noise_um`): readings of one run at one target beyond the first,
#: or else the residual's n - tr H of its GCV fit. At 10 the noise's relative sd is
#: 1 / sqrt(2 * 10) = 22 %.
MIN_OWN_NOISE_DOF = 10


def _machine_noise_um(fits: dict) -> tuple[float | None, list[str]]:
    """``(sigma um, weak components)``: the components whose own readings give their noise fewer
    than :data:`MIN_OWN_NOISE_DOF` degrees of freedom, and the noise sd pooled over the others
    (their replicate scatter where they read a target more than once, else their GCV fit's
    noise), None where no component has enough.

    A component read once at few targets cannot tell its noise from its form: GCV's residual has
    only the degrees of freedom the shape leaves, and it smooths the form away. On the random
    sweep's seed 64 (tests/foreign_fuzz.py: every run one forward pass) XY was read at 5 targets
    over 170 mm: GCV took its 15.9 um form down to 0.5 um, with 0.17 um of noise that the other
    components' 35-44 targets per run show, and the diagnosis gave the rest to a 10 um
    positioning error of Y. Weak components are smoothed by UBRE with the pooled noise
    (``lsq``'s ``known_noise_um``)."""
    own = []
    for f in fits.values():
        st = f.stats
        dof_rep = int(st["noise_replicate_dof"])
        own.append((st["noise_replicate_um"] ** 2, dof_rep) if dof_rep
                   else (f.noise_um**2, st["n_points"] - 2 * st["n_runs"] - st["edf"]))
    s2, weak = pool_own_noise(own)
    return (None if s2 is None else float(np.sqrt(s2))), [c for c, w in zip(fits, weak) if w]


def pool_own_noise(own: list[tuple[float, float]]) -> tuple[float | None, list[bool]]:
    """``(pooled variance or None, weak per entry)`` of components' own noise estimates ``own``
    [(variance, degrees of freedom)]: weak where fewer than :data:`MIN_OWN_NOISE_DOF` degrees of
    freedom (or no finite variance), the variance pooled by degrees of freedom over the others,
    None where none is left. Shared by fitting's lsq (:func:`_machine_noise_um`) and the
    diagnosis' shapes (``diagnosis.shapes.build_shapes``)."""
    weak = [not (dof >= MIN_OWN_NOISE_DOF and np.isfinite(s2)) for s2, dof in own]
    dof_sum = sum(dof for (s2, dof), w in zip(own, weak) if not w)
    pooled = sum(s2 * dof for (s2, dof), w in zip(own, weak) if not w)
    return (pooled / dof_sum if dof_sum else None), weak


def _reading_errors(columns, sel: np.ndarray, run_id: np.ndarray, axis: np.ndarray, err: np.ndarray,
                    travel: np.ndarray, pos_all: dict) -> tuple[np.ndarray, list[str], set]:
    """``(keep (m,) bool, notes, untested)``: the straightness rows ``sel`` (m,) that are not
    isolated reading errors, one warning per row left out, and the run_ids the screen could not
    test (one pass). Positions and errors must be finite for the screen; if any is not, every
    row is kept and the component loop names the bad row."""
    from .campaigns import iso_utc, measured_at_us
    from .outliers import screen_outliers

    fw = travel == "forward"
    pos = _moving_position(axis, pos_all)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(err))):
        return np.ones(sel.size, dtype=bool), [], set()
    rid = np.unique(run_id, return_inverse=True)[1]
    tk = measured_at_us(columns["measured_at"]) if "measured_at" in columns else None
    timed = tk is not None and bool(np.all(np.isfinite(tk[sel])))
    t = tk[sel] if timed else np.arange(sel.size, dtype=float)
    order = np.lexsort((np.arange(sel.size), t, rid))
    sc = screen_outliers(rid[order], pos[order], err[order], fw[order])
    flagged = np.zeros(sel.size, dtype=bool)
    flagged[order[sc.flagged]] = True
    notes = []
    dev, z = np.full(sel.size, np.nan), np.full(sel.size, np.nan)
    dev[order], z[order] = sc.deviation_um, sc.z
    for i in np.flatnonzero(flagged):
        when = f"measured_at {iso_utc(t[i])}" if timed else f"row {int(sel[i])}"
        notes.append(f"run {str(run_id[i])!r} ({'forward' if fw[i] else 'reverse'}, {when}) at "
                     f"{axis[i].lower()} = {pos[i]:.3f} mm: {dev[i]:+.2f} um from its run's other passes "
                     f"at that target ({abs(z[i]):.1f} sd, bound {sc.threshold_z:.1f}); left out as a reading error")
    untested = set(run_id.tolist()) - set(run_id[np.isfinite(dev)].tolist())
    return ~flagged, notes, untested


def _one_pass_errors(columns, sel, comp, pos_all, err, run_id, travel, fits, untested) -> tuple[np.ndarray, list[str]]:
    """``(keep (m,) bool, notes)``: reading errors of the ``untested`` runs (one pass) against
    their neighbours in the residual of their component's fit (:func:`isolated_readings`)."""
    from .campaigns import iso_utc, measured_at_us
    from .outliers import isolated_readings, rounding_step

    keep = np.ones(sel.size, dtype=bool)
    rows = np.isin(run_id, sorted(untested)) & np.isin(comp, list(fits))
    if not rows.any():
        return keep, []
    idx = np.flatnonzero(rows)
    pos = _moving_position(comp.astype("U1"), pos_all)[idx]
    r = err[idx] - _shape_at(fits, comp[idx], pos)
    flagged, dev, z, t_z = isolated_readings(np.unique(run_id[idx], return_inverse=True)[1], pos, r,
                                             travel[idx] == "forward", comp[idx], step_um=rounding_step(err[idx]))
    tk = measured_at_us(columns["measured_at"]) if "measured_at" in columns else None
    notes = []
    for j in np.flatnonzero(flagged):
        i = idx[j]
        t = tk[sel[i]] if tk is not None else np.nan
        when = f"measured_at {iso_utc(t)}" if np.isfinite(t) else f"row {int(sel[i])}"
        notes.append(f"run {str(run_id[i])!r} ({travel[i]}, {when}) at {comp[i][0].lower()} = {pos[j]:.3f} mm: "
                     f"{dev[j]:+.2f} um from its neighbours along the pass in the fit's residual "
                     f"({abs(z[j]):.1f} sd, bound {t_z:.1f}); left out as a reading error")
        keep[i] = False
    return keep, notes


def _moving_position(axis: np.ndarray, pos_all: dict) -> np.ndarray:
    """(m,) each straightness row's position along its moving ``axis`` (m,), mm."""
    pos = np.full(axis.size, np.nan)
    for a in _POS:
        m = axis == a
        pos[m] = pos_all[a][m]
    return pos


def _shape_at(fits: dict, comp: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(k,) each row's component shape at its position, um."""
    out = np.zeros(pos.size)
    for c in np.unique(comp):
        m = comp == c
        out[m] = fits[str(c)](pos[m])
    return out
