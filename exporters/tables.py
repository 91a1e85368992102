"""Compensation tables from a spatial error model (pure numerics: no I/O).

A controller's cross-error table (Siemens Sinumerik CEC, Heidenhain and Fanuc straightness
tables alike) maps the position of one *input* axis P to a correction on one *output* axis Q,
sampled at a fixed pitch and interpolated linearly between points. The straightness-only model
(contracts §2) is a sum of such one-axis functions, so it is represented exactly up to the
linear interpolation between table points; effect terms that depend on the machine state
(temperature, load, travel direction) or on two axes at once (Abbe) are not. This module samples
the model at the reference state (20 °C, ``no_load``, mean of forward and reverse) and reports
how much of the model the tables cannot carry, measured on a grid of the volume.

The correction is the negative of the predicted error (contracts §3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fitting.spatial import travel_by_axis_mm

AXES = ("X", "Y", "Z")

#: Largest correction a table may hold, µm: Sinumerik's default limit of the summed cross-error
#: compensation per axis, MD32720 $MA_CEC_MAX_SUM = 1 mm. Straightness of large machines is tens
#: to a few hundred µm (seed paper: 200 µm over 14.3 m); a correction near 1 mm means a wrong
#: model or a machine to repair, not to compensate. Larger tables are refused, never clipped.
DEFAULT_MAX_CORRECTION_UM = 1000.0

#: Most points per table. Controllers size their tables by machine data (Sinumerik: MD18342
#: $MN_MM_CEC_MAX_POINTS); 1025 points (1024 intervals) is the largest default this exporter
#: writes, and ``--pitch-mm`` overrides the automatic choice.
MAX_TABLE_POINTS = 1025

#: The automatic pitch is the coarsest travel/2^k whose linear interpolation between table points
#: stays within this of the model, µm: a tenth of a laser straightness measurement's noise
#: (0.5-1 µm), so the table adds nothing measurable to the model's own error.
INTERPOLATION_TOL_UM = 0.1

#: Samples per table interval used to measure the interpolation error of a candidate pitch.
SUBSAMPLES = 8

#: Points of the volume on which the tables' reproduction of the model is verified: uniformly
#: random (fixed seed, so an export is reproducible), hence between table nodes, where the
#: interpolation error lives.
CHECK_POINTS = 20_000


class UnsafeTableError(ValueError):
    """A table would hold a correction beyond the safe limit: refused, nothing is written."""


@dataclass(frozen=True)
class Table:
    """One compensation table: correction on ``output_axis`` as a function of ``input_axis``.

    Attributes
    ----------
    input_axis, output_axis : axis letters, different.
    start_mm, pitch_mm : first point and spacing of the table, mm.
    correction_um : (n,) correction at ``start_mm + i * pitch_mm``, µm (= -predicted error).
    """

    input_axis: str
    output_axis: str
    start_mm: float
    pitch_mm: float
    correction_um: np.ndarray

    @property
    def positions_mm(self) -> np.ndarray:
        return self.start_mm + self.pitch_mm * np.arange(self.correction_um.size)

    @property
    def end_mm(self) -> float:
        return float(self.positions_mm[-1])

    def __call__(self, p_mm: np.ndarray) -> np.ndarray:
        """Linear interpolation, held at the ends (as a controller does)."""
        return np.interp(p_mm, self.positions_mm, self.correction_um)


def candidate_pitches_mm(length_mm: float, max_points: int = MAX_TABLE_POINTS) -> list[float]:
    """Pitches (mm), coarse to fine, that divide ``length_mm`` into 8, 16, 32, ... intervals, so
    that a table spans the travel exactly, with at most ``max_points`` points."""
    out = []
    intervals = 8
    while intervals + 1 <= max_points:
        out.append(length_mm / intervals)
        intervals *= 2
    return out


def _axis_samples(model, ref, i, lo, hi, pitch):
    n = int(np.floor((hi - lo) / pitch + 1e-9)) + 1
    p = lo + pitch * np.arange(n)
    xyz = np.repeat(ref[None, :], n, axis=0)
    xyz[:, i] = p
    return p, xyz


def _interpolation_error_um(model, ref, base, i, lo, hi, pitch) -> float:
    p, xyz = _axis_samples(model, ref, i, lo, hi, pitch)
    nodes = _predict(model, xyz) - base
    fine_p = np.linspace(lo, hi, (len(p) - 1) * SUBSAMPLES + 1)
    fine = np.repeat(ref[None, :], fine_p.size, axis=0)
    fine[:, i] = fine_p
    exact = _predict(model, fine) - base
    approx = np.stack([np.interp(fine_p, p, nodes[:, j]) for j in range(3)], axis=1)
    return float(np.max(np.abs(exact - approx)))


def choose_pitch_mm(model, ref, base, i, lo, hi) -> tuple[float, float]:
    """Coarsest candidate pitch within :data:`INTERPOLATION_TOL_UM` (or the finest allowed),
    and its interpolation error, µm."""
    err = np.inf
    for pitch in candidate_pitches_mm(hi - lo):
        err = _interpolation_error_um(model, ref, base, i, lo, hi, pitch)
        if err <= INTERPOLATION_TOL_UM:
            break
    return pitch, err


def _reference_state(n: int) -> dict:
    return {
        "temperature_c": np.full(n, 20.0),
        "condition": np.full(n, "no_load", dtype=object),
        "travel": np.full(n, None, dtype=object),
    }


def _predict(model, xyz: np.ndarray) -> np.ndarray:
    d = model.predict(xyz[:, 0], xyz[:, 1], xyz[:, 2], **_reference_state(len(xyz)))
    return np.stack(d, axis=1)


def build_tables(model, *, pitch_mm: float | None = None, max_correction_um: float = DEFAULT_MAX_CORRECTION_UM):
    """Sample ``model`` into one table per (input axis, output axis) pair it moves.

    Table P->Q holds ``-(dQ(p, ref) - dQ(ref))``: the change of the Q error as axis P moves
    from the reference corner (every axis at the low end of its travel), so that the sum of
    the tables plus one constant reproduces a separable model.

    Parameters
    ----------
    model : a ``fitting.SpatialModel``.
    pitch_mm : table pitch, mm (default per axis: :func:`choose_pitch_mm`).
    max_correction_um : safe limit; a table beyond it raises :class:`UnsafeTableError`.

    Returns
    -------
    tables : list[Table]
    check : dict with ``unrepresented_max_um`` and ``unrepresented_rms_um`` (model minus
        tables at 20 000 random points of the volume: what the tables cannot carry,
        e.g. two-axis terms), ``interpolation_max_um`` (largest error of the linear
        interpolation between table points along each axis), ``max_correction_um``.
    """
    travel = travel_by_axis_mm(model.components)
    ref = np.array([travel.get(a, (0.0, 0.0))[0] for a in AXES])
    base = _predict(model, ref[None, :])[0]
    tables = []
    interpolation_max_um = 0.0
    for i, p_axis in enumerate(AXES):
        if p_axis not in travel:
            continue
        lo, hi = travel[p_axis]
        if pitch_mm:
            pitch = float(pitch_mm)
            if (hi - lo) / pitch + 1 > MAX_TABLE_POINTS:
                raise ValueError(f"pitch {pitch:g} mm gives more than {MAX_TABLE_POINTS} points over the {p_axis} travel")
            interp_err = _interpolation_error_um(model, ref, base, i, lo, hi, pitch)
        else:
            pitch, interp_err = choose_pitch_mm(model, ref, base, i, lo, hi)
        interpolation_max_um = max(interpolation_max_um, interp_err)
        p, xyz = _axis_samples(model, ref, i, lo, hi, pitch)
        delta = _predict(model, xyz) - base
        for j, q_axis in enumerate(AXES):
            # j == i: a positioning (pitch-error) table, the one-axis mode of the same tables
            if not np.any(np.abs(delta[:, j]) > 0):
                continue
            correction = -delta[:, j]
            worst = int(np.argmax(np.abs(correction)))
            if abs(correction[worst]) > max_correction_um:
                raise UnsafeTableError(
                    f"table {p_axis}->{q_axis}: correction {correction[worst]:.1f} um at "
                    f"{p_axis} = {p[worst]:g} mm exceeds the safe limit of {max_correction_um:g} um; "
                    f"nothing exported (check the model, or raise the limit knowingly)"
                )
            tables.append(Table(p_axis, q_axis, float(lo), pitch, correction))
    return tables, {**_check(model, tables, travel, ref, base), "interpolation_max_um": interpolation_max_um}


def _check(model, tables, travel, ref, base) -> dict[str, float]:
    rng = np.random.default_rng(0)
    grid = np.stack(
        [rng.uniform(*travel[a], CHECK_POINTS) if a in travel else np.full(CHECK_POINTS, ref[i])
         for i, a in enumerate(AXES)],
        axis=1,
    )
    modelled = -(_predict(model, grid) - base)
    tabulated = np.zeros_like(modelled)
    for t in tables:
        tabulated[:, AXES.index(t.output_axis)] += t(grid[:, AXES.index(t.input_axis)])
    diff = modelled - tabulated  # both are zero at the reference corner
    biggest = max((float(np.max(np.abs(t.correction_um))) for t in tables), default=0.0)
    return {
        "unrepresented_max_um": float(np.max(np.abs(diff))),
        "unrepresented_rms_um": float(np.sqrt(np.mean(diff**2))),
        "max_correction_um": biggest,
    }


#: Machine states at which each model term is compared with the reference state (20 °C, no
#: load, mean of both travel directions) to tell whether the tables, sampled at the reference,
#: carry it: a few degrees off, cutting, and each direction of motion.
_PROBE_STATES = (
    {"temperature_c": 25.0}, {"temperature_c": 15.0}, {"condition": "cutting"},
    {"travel": "forward"}, {"travel": "reverse"},
)


def term_summaries(model, n_points: int = 2000) -> list[dict]:
    """What the tables do with each of the model's effect terms.

    For every term (``model.terms``): its serialised parameters, ``state_dependent`` (its
    prediction changes with temperature, load or direction of motion: the tables hold it at the
    reference state only, so a controller needs its own compensation for the rest, e.g.
    direction-dependent tables for a reversal), and ``outside_tables_max_um`` (the largest part of
    it at the reference state that one-axis tables cannot carry, e.g. an Abbe term coupling two
    axes). Found numerically at random points of the travel, so any term type is classified.
    """
    travel = travel_by_axis_mm(model.components)
    if not model.terms:
        return []
    rng = np.random.default_rng(1)
    ref = np.array([travel.get(a, (0.0, 0.0))[0] for a in AXES])
    pts = np.stack([rng.uniform(*travel[a], n_points) if a in travel else np.full(n_points, ref[i])
                    for i, a in enumerate(AXES)], axis=1)
    x, y, z = pts.T
    ref_state = _reference_state(n_points)  # travel None per row: the mean of both directions
    base_state = _reference_state(1)
    out = []
    for t in model.terms:
        at_ref = np.stack(t.predict(x, y, z, ref_state), axis=1)
        changed = 0.0
        for st in _PROBE_STATES:
            other = np.stack(t.predict(x, y, z, {**ref_state, **st}), axis=1)
            changed = max(changed, float(np.max(np.abs(other - at_ref))))
        # separable part: sum over axes of the term along each axis from the reference corner
        base = np.stack(t.predict(*ref[:, None], base_state), axis=1)[0]
        sep = np.zeros_like(at_ref)
        for i in range(3):
            q = np.repeat(ref[None, :], n_points, axis=0)
            q[:, i] = pts[:, i]
            sep += np.stack(t.predict(*q.T, ref_state), axis=1) - base
        rest = at_ref - base - sep
        out.append({"term": getattr(t, "term_name", type(t).__name__), **t.to_dict(),
                    "state_dependent": bool(changed > 1e-9), "state_change_max_um": changed,
                    "outside_tables_max_um": float(np.max(np.abs(rest)))})
    return out

