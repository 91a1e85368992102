"""The measured rows of one machine, arranged for the closed loop (contracts §1).

Every v1 row measures the true volumetric error Δ(x, y, z) = (dx, dy, dz) projected on a unit
vector ``u``, plus a nuisance of its run:

- ``straightness`` rows and ``diagonal`` rows with ``direction`` X/Y/Z: ``u`` is that axis; the
  nuisance is a straight line ``a + b s`` of the run (s = distance along the run's path);
- ``diagonal`` rows with ``direction = path``: ``u`` is the unit vector of the run's *forward*
  path (from the first to the last forward point in time), the nuisance a constant.

So anything the model adds enters every row as ``u · Δ_term(x, y, z, state)``, and the
nuisance is removed by projecting each run onto the complement of its (1, s) or (1) columns
(:meth:`Measurements.project`). Positions are machine coordinates in mm (any origin or sign),
errors um. Nothing here reads a simulator's truth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np

from fitting.campaigns import measured_at_us
from fitting.outliers import pass_index

__all__ = ["Measurements", "run_kind", "diagonal_rows", "AXES", "COMPONENTS", "PLANES", "REQUIRED_COLUMNS", "REFERENCE_TEMPERATURE_C"]

AXES = ("X", "Y", "Z")
#: The six straightness components (contracts §2), moving axis then direction.
COMPONENTS = ("XY", "XZ", "YX", "YZ", "ZX", "ZY")
#: Squareness planes PQ: ΔP += urad * q * 1e-3 (DESIGN conventions).
PLANES = ("XY", "YZ", "ZX")
#: ISO 1: reference temperature of dimensional metrology, °C (also the `predict` default).
REFERENCE_TEMPERATURE_C = 20.0
REQUIRED_COLUMNS = ("run_id", "test", "axis", "direction", "x_mm", "y_mm", "z_mm", "error_um", "travel")
_POS = ("x_mm", "y_mm", "z_mm")
#: A moving axis's displacement over a pass below this (mm) counts as "not moving": commanded
#: positions are written at 1 um, so 0.01 mm is far above formatting noise and far below any pass.
MOTION_TOL_MM = 0.01
#: A run needs this many distinct points for its nuisance (line: 2 parameters) to leave information.
MIN_RUN_POINTS = 3
#: Microseconds per hour (drift rates are in um/h).
US_PER_HOUR = 3.6e9
#: Share of a run's centred time (sum of squares) that must remain once its set-up line is
#: removed for the run to carry a drift of its own. Forward then reverse leaves 1/4 (ramp up and
#: down about a shared line).
DRIFT_MIN_SHARE = 1e-6
#: A run carries a drift only if it goes back over its positions: it rises and falls in s, each
#: by more than this share of its span (forward then reverse, or repeated cycles). A single pass
#: takes each position once, so its time is a function of position and a drift is a shape of
#: that run; uneven targets at a steady pace leave ~1 % of the time off the set-up line, and a
#: rate on that (up to 6 mm/h on one-pass runs) took the shapes' misfit at single targets.
DRIFT_MIN_RETURN_SHARE = 0.5
#: Largest correlation, within a run and after its nuisance, between time and the pass a row is
#: in for the run to carry a drift. A steady run (forward then reverse at one speed) gives
#: sqrt(3)/2 = 0.87; one time stamp per pass gives 1, and its "drift" is a reversal of that run.
DRIFT_MAX_PASS_CORRELATION = 0.99


def run_kind(test: np.ndarray, axis: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(m,) str kind of a run from its (m,) ``test``, ``axis`` and ``direction`` values, e.g.
    ``"straightness X Y"`` or ``"diagonal XYZ path"``."""
    t, a, d = (np.asarray(v).astype(str) for v in (test, axis, direction))
    return np.char.add(np.char.add(np.char.add(t, " "), a), np.char.add(" ", d))


def diagonal_rows(meas: "Measurements", moving: str, direction: str) -> np.ndarray:
    """(n,) bool: the diagonal runs' rows along which axis ``moving`` moves and whose measuring
    direction has a ``direction`` part, the rows that see a term of component
    ``moving + direction`` beyond what straightness runs see."""
    return ((meas.run_test[meas.run] == "diagonal") & (meas.motion[:, AXES.index(moving)] != 0.0)
            & (meas.u[:, AXES.index(direction)] != 0.0))


def _column(columns: Mapping[str, np.ndarray], name: str, n: int | None):
    if name not in columns:
        raise ValueError(f"diagnose: column {name!r} is missing (need {list(REQUIRED_COLUMNS)})")
    a = np.asarray(columns[name])
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        raise ValueError(f"diagnose: column {name!r} has shape {a.shape}, expected ({n},)")
    return a


def _fixed_axes_at_set_up(P: np.ndarray, rid: np.ndarray, starts: np.ndarray, counts: np.ndarray,
                          straight: np.ndarray, run_axis: np.ndarray, diagonal: np.ndarray) -> np.ndarray:
    """(n, 3) positions ``P`` (n, 3) mm, rows grouped by run (``rid`` (n,), ``starts`` and
    ``counts`` (R,)), with each straightness run's fixed axes (``straight`` (R,) bool; every axis
    but ``run_axis`` (R,)) at the run's median: where it was set up. Tools that write the
    positions as reached scatter them by the servo's following error and the units' rounding
    (ingest accepts up to schemas.v1.FIXED_AXIS_TOL_MM); a term that no straightness run sees (a
    line along it, or a constant) would otherwise keep that scatter times its slope across the
    run, and look seen: on the random sweep (tests/foreign_fuzz.py --fixed-jitter-mm 0.005) a
    positioning shape of Z kept 1e-3 of itself on X's runs written +-5 um about their Z.

    The same for the axis a face diagonal (``diagonal`` (R,) bool, ``run_axis`` e.g. ``"XY"``)
    does not move: scattered +-20 um, an XY face diagonal's line tilted 1e-5 out of its face
    and its Z moved 0.04 mm over a pass, so it "moved" Z and saw YZ and XZ; the free shape of
    an unmeasured YZ then took 32 segments from its 38 targets, and with them a 59 urad YZ
    squareness (the random sweep's seed 253, --diagonal-jitter-mm 0.02), and an Abbe error of
    ZX seen through its path came out as a 28 urad XY squareness (seed 91)."""
    out = P.copy()
    for k, a in enumerate(AXES):
        rows = ((straight & (run_axis != a)) | (diagonal & (np.char.find(run_axis.astype(str), a) < 0)))[rid]
        if not np.any(rows):
            continue
        v = P[np.lexsort((P[:, k], rid)), k]  # sorted within each run (rows are grouped by run)
        med = 0.5 * (v[starts + (counts - 1) // 2] + v[starts + counts // 2])
        out[rows, k] = med[rid[rows]]
    return out


#: A diagonal run whose readings all lie within this of their target on its line (mm) keeps its
#: positions as written: commanded positions written to 1 um on each axis lie up to
#: sqrt(3) / 2 um off their line (the simulator's, 0.4-0.6 um), and stay as the tool wrote them.
DIAGONAL_AS_WRITTEN_MM = 2e-3


def _diagonals_at_targets(P: np.ndarray, starts: np.ndarray, counts: np.ndarray, diagonal: np.ndarray) -> np.ndarray:
    """(n, 3) positions ``P`` (n, 3) mm, rows grouped by run (``starts``, ``counts`` (R,)), with
    each diagonal run's (``diagonal`` (R,) bool) readings at their targets on its line: the
    run's principal line through its rows (:func:`schemas.rules.principal_line`, which ingest
    holds a diagonal within
    schemas.v1.FIXED_AXIS_TOL_MM + DIAGONAL_LINE_TOL_REL x its length of it), at the mean path
    position of each target's readings.

    A diagonal test (ISO 230-6) reads the displacement along one line at a set of targets; a
    tool that writes the positions reached scatters each reading about its target by the servo's
    following error, across the path and along it (a target's forward and reverse readings
    apart). Every term of the model is evaluated at the rows' positions, so on a body diagonal
    written as commanded the shapes of the three axes are each a function of the one path
    coordinate; scattered, their combinations that vanish on the path are seen at the scatter's
    size over the knot spacing, and free or weakly penalised shapes take them. On the random
    sweep (tests/foreign_fuzz.py) with the diagonals scattered +-20 um on each axis, seed 3 got
    an identifiable 421 um positioning shape of Z and a thermal term of Y, applied, and seed 1
    lost its periodic ZY error; at their targets on the line both give the findings of the
    positions as commanded (with diagnosis.joint.MIN_INFORMATION_SHARE and
    diagnosis.core.STANDIN_RCOND: tests/test_foreign_data.py,
    test_diagonals_written_as_reached_change_no_finding). Targets are grouped as a straightness run's are
    (:func:`fitting.component.cluster_positions`, the scatter of one run's readings about its
    targets included). A run whose rows all lie within :data:`DIAGONAL_AS_WRITTEN_MM` of their
    target on the line keeps its positions as written, and so does one whose targets that
    grouping cannot tell (a target's readings spread over more than 1/SCATTER_SEPARATION of the
    closest targets' spacing: readings closer than the tolerance chain into one)."""
    from fitting.component import MIN_RUN_DISTINCT_POSITIONS, SCATTER_SEPARATION, TARGET_TOL_MM, cluster_positions
    from schemas.rules import principal_line

    out = P.copy()
    if not np.any(diagonal):
        return out
    rid = np.repeat(np.arange(counts.size), counts)
    s_all, u = principal_line(P, rid, counts, starts)[3:]
    for r in np.flatnonzero(diagonal):  # one pass per run, not per point
        rows = slice(int(starts[r]), int(starts[r] + counts[r]))
        s = s_all[rows]
        if not np.ptp(s) > 0.0:
            continue  # a run that does not move is refused with its row (Measurements.from_columns)
        gid, centres = cluster_positions(s, TARGET_TOL_MM, np.zeros(s.size, dtype=np.int64))
        lo = np.full(centres.size, np.inf)
        np.minimum.at(lo, gid, s)
        hi = np.full(centres.size, -np.inf)
        np.maximum.at(hi, gid, s)
        if centres.size < MIN_RUN_DISTINCT_POSITIONS or np.max(hi - lo) > np.min(np.diff(centres)) / SCATTER_SEPARATION:
            continue  # no targets to tell (readings closer than the tolerance chained): as written
        on_line = P[rows].mean(axis=0) + centres[gid][:, None] * u[r]  # the centroid: s's origin
        if np.max(np.linalg.norm(P[rows] - on_line, axis=1)) > DIAGONAL_AS_WRITTEN_MM:
            out[rows] = on_line
    return out


def _opposite_passes(disp: np.ndarray, present: np.ndarray, t: np.ndarray, first_row: np.ndarray,
                     last_row: np.ndarray, time_known: bool) -> np.ndarray:
    """Each pass's displacement ``disp`` (2R, 3) (pass 2r a run's reverse rows, 2r + 1 its
    forward rows; last row less first in time order), with a pass that time does not order
    turned to move opposite to its run's other pass. A run's forward and reverse passes move
    opposite ways; where every row of a pass shares one measured_at (a tool that stamps the run,
    not the reading), the file's row order stood in for time, and a file sorted by position then
    moves both passes the same way: the direction of motion of each axis (reversal, lost motion)
    came out the same in both, and on a campaign with a 5 um reversal whose straightness runs
    were so written the noise came out 1.28 um for 0.3 (tests/test_foreign_data.py). Such a pass
    takes the other's direction, reversed (the reverse pass if neither is ordered in time). A
    diagonal's path direction comes from the same order (Measurements.u) and has nothing else to
    come from: ingest warns of such passes (schemas.rules, ``untimed_pass``). ``present`` (2R,) bool, ``t`` (n,) time key of the rows in time
    order, ``first_row``/``last_row`` (2R,) each pass's first and last row there, ``time_known``
    whether measured_at was given at all (if not, the file's order is the time order)."""
    if not time_known:
        return disp
    out = disp.copy()
    R = disp.shape[0] // 2
    rev, fwd = 2 * np.arange(R), 2 * np.arange(R) + 1
    timed = np.zeros(disp.shape[0], dtype=bool)
    timed[present] = t[last_row[present]] > t[first_row[present]]
    moving = (np.abs(disp[fwd]) > MOTION_TOL_MM) & (np.abs(disp[rev]) > MOTION_TOL_MM)
    same = present[fwd] & present[rev] & np.any(moving & (np.sign(disp[fwd]) == np.sign(disp[rev])), axis=1)
    turn_rev = same & ~timed[rev]
    turn_fwd = same & timed[rev] & ~timed[fwd]
    out[rev[turn_rev]] = -disp[rev[turn_rev]]
    out[fwd[turn_fwd]] = -disp[fwd[turn_fwd]]
    return out


#: Columns :meth:`Measurements.project` takes at a time. The projection's temporaries (run means,
#: slopes, weights) are each as large as its input; the straightness design of a dense campaign
#: (105 000 rows x 366 columns, 0.3 GB) held four of them at once. 64 columns keep them to a
#: few percent of that, with as few Python steps as the design has blocks of 64.
PROJECT_COLUMNS = 64


@dataclass(eq=False)
class Measurements:
    """All rows of one machine, sorted by run (then by the caller's row order).

    Attributes (n rows, R runs)
    ----------
    order : (n,) int, index into the caller's columns of each row.
    y_um : (n,) measured error_um.
    pos_mm : (n, 3) commanded x, y, z, mm.
    u : (n, 3) unit vector the row measures along.
    s_mm : (n,) coordinate along the run's path (nuisance line variable), mm.
    run : (n,) int in [0, R); run_ids (R,) str; run_line (R,) bool (True: nuisance a + b s).
    run_test, run_axis, run_direction : (R,) str.
    starts, counts : (R,) row slices of each run.
    motion : (n, 3) direction of motion of each axis at the row: +1 toward +, -1 toward -, 0 at rest.
    travel : (n,) str 'forward' | 'reverse'.
    temperature_c : (n,) float or None (column absent / all missing).
    cutting : (n,) bool (condition == 'cutting'); has_condition: whether the column was given.
    component : (n,) str, the straightness component of the row ('' for diagonal rows).
    travel_mm : axis -> (lo, hi), range of all commanded positions.
    """

    order: np.ndarray
    y_um: np.ndarray
    pos_mm: np.ndarray
    u: np.ndarray
    s_mm: np.ndarray
    run: np.ndarray
    run_ids: np.ndarray
    run_line: np.ndarray
    run_test: np.ndarray
    run_axis: np.ndarray
    run_direction: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    motion: np.ndarray
    travel: np.ndarray
    temperature_c: np.ndarray | None
    cutting: np.ndarray
    has_condition: bool
    component: np.ndarray
    travel_mm: dict
    #: (n,) time of each row, hours from its run's first row; None when ``measured_at`` is absent
    #: or unreadable (rows are then ordered as given and no drift can be told from them)
    t_h: np.ndarray | None = None
    #: (R,) bool: runs whose nuisance also holds a drift in time, rate * (t - its run mean),
    #: besides their set-up line (:meth:`with_drift`); None: no run
    drift_runs: np.ndarray | None = None
    #: (R,) weight of each run's rows in every fit, reference noise / the run's instrument noise
    #: (:meth:`with_weights`); None: every row alike
    run_weight: np.ndarray | None = None
    #: (R,) bool: runs with at least one temperature_c reading; None where ``temperature_c`` is
    #: None (no reading at all). A run without any is taken at the reference temperature.
    run_temperature_known: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.y_um.size

    @property
    def R(self) -> int:
        return self.run_ids.size

    # -------------------------------------------------------------- construction
    @classmethod
    def from_columns(cls, columns: Mapping[str, np.ndarray], exclude: np.ndarray | None = None) -> "Measurements":
        """Arrange v1 columns (contracts §1) of ONE machine; ``exclude`` (n,) bool: rows left out
        (isolated reading errors, :func:`fitting.outliers.screen_outliers`), still checked.

        Raises ValueError naming the row (0-based index into ``columns``), column and value for
        a missing column, a non-finite position/error, an unknown test/axis/direction/travel, a
        run with fewer than :data:`MIN_RUN_POINTS` points, or several machines.
        """
        y0 = _column(columns, "error_um", None).astype(float)
        n = y0.size
        if n == 0:
            raise ValueError("diagnose: no rows")
        if "machine_id" in columns:
            mids = np.unique(_column(columns, "machine_id", n).astype(str))
            if mids.size > 1:
                raise ValueError(f"diagnose: {mids.size} machines in the data ({list(mids[:5])}); one at a time")
        run_id = _column(columns, "run_id", n).astype(str)
        test = _column(columns, "test", n).astype(str)
        axis = _column(columns, "axis", n).astype(str)
        direc = _column(columns, "direction", n).astype(str)
        travel = _column(columns, "travel", n).astype(str)
        pos = np.column_stack([_column(columns, c, n).astype(float) for c in _POS])
        for name, arr in (("error_um", y0), ("x_mm", pos[:, 0]), ("y_mm", pos[:, 1]), ("z_mm", pos[:, 2])):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"diagnose: row {i}, column {name}: not finite (value {arr[i]!r}; "
                                 f"run {run_id[i]!r}; {bad.size} such rows)")
        straight = test == "straightness"
        diag = test == "diagonal"
        checks = (
            ("test", ~(straight | diag), test),
            ("axis", (straight & ~np.isin(axis, AXES)) | (diag & ~np.isin(axis, ("XY", "YZ", "ZX", "XYZ"))), axis),
            ("direction", (straight & (~np.isin(direc, AXES) | (direc == axis)))
             | (diag & ~np.isin(direc, AXES + ("path",))), direc),
            ("travel", ~np.isin(travel, ("forward", "reverse")), travel),
        )
        for name, bad, arr in checks:
            if np.any(bad):
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"diagnose: row {i}, column {name}: invalid value {arr[i]!r} "
                                 f"(test {test[i]!r}, axis {axis[i]!r}, direction {direc[i]!r})")
        tkey = measured_at_us(columns["measured_at"]) if "measured_at" in columns else None
        time_known = tkey is not None and bool(np.all(np.isfinite(tkey)))
        if tkey is None:
            tkey = np.arange(n, dtype=float)
        tkey = np.where(np.isfinite(tkey), tkey, np.arange(n, dtype=float))

        run_ids, rid = np.unique(run_id, return_inverse=True)
        order = np.lexsort((np.arange(n), tkey, rid))  # by run, then time, then row
        if exclude is not None:
            order = order[~np.asarray(exclude, dtype=bool)[order]]
        rid = rid[order]
        if exclude is not None:  # a run whose every row is left out is no run of these rows
            used = np.unique(rid)
            run_ids, rid = run_ids[used], np.searchsorted(used, rid)
        R = run_ids.size
        counts = np.bincount(rid, minlength=R)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        first = order[starts]
        # one test/axis/direction per run
        for name, arr in (("test", test), ("axis", axis), ("direction", direc)):
            mism = arr[order] != arr[first][rid]
            if np.any(mism):
                i = int(order[np.flatnonzero(mism)[0]])
                raise ValueError(f"diagnose: row {i}, column {name}: run {run_id[i]!r} mixes "
                                 f"{arr[first][rid][order == i][0]!r} and {arr[i]!r}")
        few = np.flatnonzero(counts < MIN_RUN_POINTS)
        if few.size:
            r = int(few[0])
            raise ValueError(f"diagnose: row {int(first[r])}: run {run_ids[r]!r} has {int(counts[r])} points; "
                             f"a run needs at least {MIN_RUN_POINTS}")
        tr = travel[order]
        run_test, run_axis, run_dir = test[first], axis[first], direc[first]
        P = _fixed_axes_at_set_up(pos[order], rid, starts, counts, run_test == "straightness", run_axis,
                                  run_test == "diagonal")
        P = _diagonals_at_targets(P, starts, counts, run_test == "diagonal")
        run_line = ~((run_test == "diagonal") & (run_dir == "path"))

        # motion of each axis per (run, travel) pass: sign of its displacement over time
        fwd = tr == "forward"
        pass_id = rid * 2 + fwd.astype(np.int64)
        n_pass = 2 * R
        # first and last row (in time) of each pass: rows are time-sorted within a run
        idx = np.arange(P.shape[0])
        first_row = np.full(n_pass, P.shape[0], dtype=np.int64)
        last_row = np.full(n_pass, -1, dtype=np.int64)
        np.minimum.at(first_row, pass_id, idx)
        np.maximum.at(last_row, pass_id, idx)
        present = last_row >= 0
        disp = np.zeros((n_pass, 3))
        disp[present] = P[last_row[present]] - P[first_row[present]]
        disp = _opposite_passes(disp, present, tkey[order], first_row, last_row, time_known)
        msign = np.where(np.abs(disp) > MOTION_TOL_MM, np.sign(disp), 0.0)
        motion = msign[pass_id]

        # unit vector of the measured direction
        u = np.zeros((P.shape[0], 3))
        dir_r = run_dir[rid]
        for k, a in enumerate(AXES):
            u[dir_r == a, k] = 1.0
        path_runs = np.flatnonzero(~run_line)
        if path_runs.size:
            # forward path: the forward pass's displacement (or minus the reverse pass's)
            dfw = disp[2 * path_runs + 1]
            drv = -disp[2 * path_runs]
            has_f = present[2 * path_runs + 1]
            d = np.where(has_f[:, None], dfw, drv)
            norm = np.linalg.norm(d, axis=1)
            bad = np.flatnonzero(norm <= MOTION_TOL_MM)
            if bad.size:
                r = int(path_runs[bad[0]])
                raise ValueError(f"diagnose: row {int(first[r])}: path diagonal run {run_ids[r]!r} does not move")
            urun = np.zeros((R, 3))
            urun[path_runs] = d / norm[:, None]
            m = ~run_line[rid]
            u[m] = urun[rid[m]]

        # path coordinate s: along the run's direction, from its first row (in time) toward
        # the row farthest from it (any affine function of s is the same nuisance family)
        ext = P[starts]
        dist = np.linalg.norm(P - ext[rid], axis=1)
        far = np.lexsort((-dist, rid))[starts]  # per run: the farthest row
        dvec = P[far] - ext
        dn = np.linalg.norm(dvec, axis=1)
        still = np.flatnonzero(dn <= MOTION_TOL_MM)
        if still.size:
            r = int(still[0])
            raise ValueError(f"diagnose: row {int(first[r])}: run {run_ids[r]!r} does not move")
        dhat = dvec / dn[:, None]
        s = np.einsum("ij,ij->i", P - ext[rid], dhat[rid])

        temp = known_t = None
        if "temperature_c" in columns:
            tc = _column(columns, "temperature_c", n)
            tc = np.array([np.nan if v is None else v for v in tc], dtype=float) if tc.dtype == object else tc.astype(float)
            tc = tc[order]
            if np.any(np.isfinite(tc)):
                # a reading missing within a run (a sensor's dropout) from the run's readings either
                # side in time; a run without any gets the reference (diagnosis.core leaves it out
                # where it would contradict a thermal change)
                temp = np.where(np.isfinite(tc), tc, REFERENCE_TEMPERATURE_C)
                known_t = np.bincount(rid, np.isfinite(tc), R) > 0
                for r in np.unique(rid[~np.isfinite(tc)]):
                    a, b = int(starts[r]), int(starts[r] + counts[r])  # the run's rows, in time order
                    ok = np.isfinite(tc[a:b])
                    if ok.any():
                        i = np.arange(b - a)
                        temp[a:b] = np.interp(i, i[ok], tc[a:b][ok])
        has_cond = "condition" in columns
        if has_cond:
            cond = _column(columns, "condition", n).astype(str)[order]
            badc = ~np.isin(cond, ("no_load", "cutting", "", "None", "nan"))
            if np.any(badc):
                i = int(order[np.flatnonzero(badc)[0]])
                raise ValueError(f"diagnose: row {i}, column condition: invalid value {cond[badc][0]!r}")
            cutting = cond == "cutting"
        else:
            cutting = np.zeros(P.shape[0], dtype=bool)
        comp = np.where(run_test[rid] == "straightness", np.char.add(run_axis[rid], run_dir[rid]), "")
        travel_mm = {a: (float(P[:, k].min()), float(P[:, k].max())) for k, a in enumerate(AXES)}
        t_h = None
        if time_known:
            ts = tkey[order]
            t_h = (ts - ts[starts][rid]) / US_PER_HOUR
        return cls(order=order, y_um=y0[order], pos_mm=P, u=u, s_mm=s, run=rid, run_ids=run_ids,
                   run_line=run_line, run_test=run_test, run_axis=run_axis, run_direction=run_dir,
                   starts=starts, counts=counts, motion=motion, travel=tr, temperature_c=temp,
                   cutting=cutting, has_condition=has_cond, component=comp, travel_mm=travel_mm, t_h=t_h,
                   run_temperature_known=known_t)

    def with_drift(self, runs: np.ndarray) -> "Measurements":
        """The same rows with a drift in time added to the nuisance of ``runs`` (R,) bool (only
        where it is not a combination of the set-up line: a run with one pass moves at one speed,
        so its time is a line in s). Requires ``t_h``."""
        if self.t_h is None:
            raise ValueError("with_drift: the rows carry no measured_at")
        return replace(self, drift_runs=np.asarray(runs, dtype=bool).copy())

    def with_weights(self, run_weight: np.ndarray) -> "Measurements":
        """The same rows weighted: :meth:`project` (and so every design column and the data of
        every fit) multiplies each run's rows by ``run_weight`` (R,) > 0 after its nuisance is
        removed, so that least squares weights a row by 1 / its instrument's noise variance
        (weighted least squares as ordinary least squares on scaled rows). The nuisance commutes
        with the weight, which is constant over a run. Residuals of a fit are then in units of
        the reference noise; :attr:`row_weight` turns them back into um."""
        w = np.asarray(run_weight, dtype=float)
        if w.shape != (self.R,) or not np.all(np.isfinite(w) & (w > 0)):
            raise ValueError(f"with_weights: need {self.R} finite weights > 0, got shape {w.shape}")
        return replace(self, run_weight=w.copy())

    @property
    def row_weight(self) -> np.ndarray:
        """(n,) each row's weight (:meth:`with_weights`; ones when unweighted)."""
        return self.weight_of_run[self.run]

    @property
    def run_kind(self) -> np.ndarray:
        """(R,) str kind of every run (:func:`run_kind`)."""
        return run_kind(self.run_test, self.run_axis, self.run_direction)

    @property
    def cycle(self) -> np.ndarray:
        """(n,) int: which of its run's passes in the same direction of travel each row is in, 0
        for the first (cached). ISO 230-2 repeats a bidirectional cycle in one set-up (five in
        its standard test); each pass starts again where the position steps back against the
        pass's direction by over half the span (:func:`fitting.outliers.pass_index`). Rows of a
        run measured once each way are all 0."""
        if not hasattr(self, "_cycle"):
            fwd = self.travel == "forward"
            pid = pass_index(self.run, self.s_mm, fwd)
            first = np.full(2 * self.R, np.iinfo(np.int64).max)
            np.minimum.at(first, self.run * 2 + fwd, pid)  # each (run, travel)'s first pass
            self._cycle = pid - first[self.run * 2 + fwd]
        return self._cycle

    @property
    def weight_of_run(self) -> np.ndarray:
        """(R,) each run's weight (:meth:`with_weights`; ones when unweighted)."""
        return np.ones(self.R) if self.run_weight is None else self.run_weight

    def drift_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """``(runs (k,), E (n, k))``: the drift columns that :meth:`with_drift` would add for
        every run, with the set-up line (or laser zero) already projected out, one per run where
        time is not a line in s; zero outside their runs."""
        t_perp, keep = self._time_perp(np.ones(self.R, dtype=bool))
        runs = np.flatnonzero(keep)
        E = np.zeros((self.n, runs.size))
        col = np.full(self.R, -1)
        col[runs] = np.arange(runs.size)
        rows = np.flatnonzero(col[self.run] >= 0)
        E[rows, col[self.run[rows]]] = t_perp[rows] * self.row_weight[rows]
        return runs, E

    def drift_fit(self, r_um: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(runs (k,), rate_um_per_h (k,), sum of squares (k,))``: the drift rate of every drift
        run (:meth:`with_drift`) in the raw residual ``r_um`` (n,), i.e. data less a model's
        prediction, after each run's set-up line (or laser zero) is taken out."""
        tp, tt, kept = self._drift
        r = self._without_line(np.asarray(r_um, dtype=float)[:, None])[:, 0]
        runs = np.flatnonzero(kept)
        rate = np.add.reduceat(tp * r, self.starts)[runs] / tt[runs]
        return runs, rate, tt[runs]

    def _time_perp(self, runs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t_perp (n,), kept (R,) bool)``: each row's time, hours, less its run's nuisance
        (mean, and slope in s for line runs), on the rows of ``runs`` where what remains holds
        more than :data:`DRIFT_MIN_SHARE` of the centred time's sum of squares; 0 elsewhere."""
        t = self.t_h
        tt0 = np.add.reduceat((t - (np.add.reduceat(t, self.starts) / self.counts)[self.run]) ** 2, self.starts)
        # with it, which pass a row is in, less the same nuisance: where time says no more than
        # that (one time stamp per pass), a drift would be a per-run reversal, and is not modelled
        ind = np.where(self.travel == "forward", 0.5, -0.5)
        tp, ip = self._without_line(np.column_stack([t, ind])).T
        tt = np.add.reduceat(tp**2, self.starts)
        ii = np.add.reduceat(ip**2, self.starts)
        ti = np.add.reduceat(tp * ip, self.starts)
        with np.errstate(invalid="ignore", divide="ignore"):
            pass_corr = np.where((ii > 0) & (tt > 0), np.abs(ti) / np.sqrt(ii * tt), 0.0)
        kept = (np.asarray(runs, dtype=bool) & (tt > DRIFT_MIN_SHARE * tt0) & (tt0 > 0)
                & (pass_corr < DRIFT_MAX_PASS_CORRELATION) & self._returns())
        return np.where(kept[self.run], tp, 0.0), kept

    def _returns(self) -> np.ndarray:
        """(R,) bool: the run goes back over its positions (:data:`DRIFT_MIN_RETURN_SHARE`): in
        time order, its largest rise and its largest fall in s both exceed that share of its span."""
        s = self.s_mm
        span = np.maximum.reduceat(s, self.starts) - np.minimum.reduceat(s, self.starts)
        shift = (float(np.ptp(s)) + 1.0) * self.run  # runs are contiguous: accumulate each on its own
        rise = np.maximum.reduceat(s - np.minimum.accumulate(s - shift) - shift, self.starts)
        fall = np.maximum.reduceat(np.maximum.accumulate(s + shift) - shift - s, self.starts)
        return (rise > DRIFT_MIN_RETURN_SHARE * span) & (fall > DRIFT_MIN_RETURN_SHARE * span) & (span > 0)

    @property
    def _drift(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Cached ``(t_perp (n,), sum of squares per run (R,), kept (R,))`` of the drift runs."""
        if self.drift_runs is None:
            return None
        if not hasattr(self, "_drift_cache"):
            tp, kept = self._time_perp(self.drift_runs)
            self._drift_cache = (tp, np.add.reduceat(tp**2, self.starts), kept)
        return self._drift_cache

    # -------------------------------------------------------------- nuisance projection
    def project(self, Y: np.ndarray) -> np.ndarray:
        """Remove each run's nuisance from Y (n,) or (n, k): its LS line in s (line runs) or its
        mean (path runs); then weight the rows (:meth:`with_weights`)."""
        Y = np.asarray(Y, dtype=float)
        one = Y.ndim == 1
        Y2 = Y[:, None] if one else Y
        if Y2.shape[1] <= PROJECT_COLUMNS:
            out = self._project_block(Y2)
        else:  # a block of columns at a time: each step's temporaries are (n, block), not (n, k)
            out = np.empty(Y2.shape)
            for j in range(0, Y2.shape[1], PROJECT_COLUMNS):
                out[:, j:j + PROJECT_COLUMNS] = self._project_block(Y2[:, j:j + PROJECT_COLUMNS])
        return out[:, 0] if one else out

    def _project_block(self, Y2: np.ndarray) -> np.ndarray:
        """(n, k) :meth:`project` of Y2 (n, k)."""
        return self._project_runs(Y2, slice(None), self.starts, np.arange(self.R))

    def _without_line(self, Y2: np.ndarray) -> np.ndarray:
        """(n, k) Y2 less each run's LS line in s (line runs) or its mean (path runs): the
        nuisance without a drift."""
        return self._line_free(Y2, slice(None), self.starts, np.arange(self.R))

    def _line_free(self, Y2: np.ndarray, rows, st: np.ndarray, runs: np.ndarray) -> np.ndarray:
        """(m, k) Y2 (m, k), the values at ``rows`` (a slice or (m,) sorted indices covering whole
        runs), less each run's LS line in s (line runs) or its mean (path runs). ``runs`` (r,)
        the runs there, each starting at row ``st`` (r,) of Y2."""
        # rows are sorted by run: a run's value repeated over its rows is np.repeat, 4-5x faster
        # than a gather by row index on (m, k), and the same numbers
        cnt = np.diff(np.r_[st, Y2.shape[0]])
        mean = np.add.reduceat(Y2, st, axis=0) / self.counts[runs][:, None]
        out = np.repeat(mean, cnt, axis=0)
        np.subtract(Y2, out, out=out)
        sc = self.s_c[rows][:, None]
        slope = np.add.reduceat(sc * out, st, axis=0) / self.sss[runs][:, None]
        slope[~self.run_line[runs]] = 0.0
        line = np.repeat(slope, cnt, axis=0)
        line *= sc
        out -= line
        return out

    def _project_runs(self, Y2: np.ndarray, rows, st: np.ndarray, runs: np.ndarray) -> np.ndarray:
        """:meth:`_line_free` of Y2 (m, k) at ``rows``, less each drift run's drift and weighted:
        the projection there (:meth:`project`)."""
        out = self._line_free(Y2, rows, st, runs)
        cnt = np.diff(np.r_[st, Y2.shape[0]])
        dr = self._drift
        if dr is not None:
            tp_all, tt, kept = dr
            tp = tp_all[rows][:, None]
            rate = np.add.reduceat(tp * out, st, axis=0) / np.where(kept[runs], tt[runs], 1.0)[:, None]
            out = out - np.repeat(rate, cnt, axis=0) * tp
        if self.run_weight is not None:
            out = out * np.repeat(self.run_weight[runs], cnt)[:, None]
        return out

    def runs_of(self, rows: np.ndarray) -> np.ndarray:
        """(m,) int row indices of every run that has a row where ``rows`` (n,) is nonzero."""
        touched = np.zeros(self.R, dtype=bool)
        touched[self.run[np.asarray(rows, dtype=bool)]] = True
        return np.flatnonzero(touched[self.run])

    def project_rows(self, Y_sub: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """:meth:`project` of a matrix that is zero outside whole runs.

        ``idx`` (m,) sorted row indices covering whole runs (:meth:`runs_of`); ``Y_sub`` (m,) or
        (m, k) its values there. Returns the projection on those rows (elsewhere it is zero):
        the cost is O(m k) instead of O(n k).
        """
        Y = np.asarray(Y_sub, dtype=float)
        one = Y.ndim == 1
        Y2 = Y[:, None] if one else Y
        run = self.run[idx]
        st = np.flatnonzero(np.concatenate([[True], run[1:] != run[:-1]]))
        out = self._project_runs(Y2, idx, st, run[st])
        return out[:, 0] if one else out

    def nuisance_basis(self, idx: np.ndarray) -> np.ndarray:
        """(m, q) orthonormal columns spanning every run's nuisance on ``idx`` (m,) sorted row
        indices covering whole runs (:meth:`runs_of`): per run its mean, its line in s (line
        runs) and its drift in time (:attr:`_drift`'s kept runs), each column zero outside its
        run. :meth:`project_rows` is ``w (Y - V V' Y)`` with this ``V`` and ``w`` the rows'
        weights (:attr:`row_weight`), so a Gram matrix of projected columns can be formed from
        sums over the raw ones (diagnosis.effects.periodic._design)."""
        idx = np.asarray(idx)
        runs, g = np.unique(self.run[idx], return_inverse=True)
        R = runs.size
        V = np.zeros((idx.size, 3 * R))  # per run: mean | line | drift, then the unused dropped
        i = np.arange(idx.size)
        V[i, g] = 1.0 / np.sqrt(self.counts[runs][g])
        line = self.run_line[runs][g]
        V[i[line], R + g[line]] = self.s_c[idx][line] / np.sqrt(self.sss[runs][g][line])
        if self._drift is not None:
            tp, tt, kept = self._drift
            k = kept[runs][g]
            V[i[k], 2 * R + g[k]] = tp[idx][k] / np.sqrt(tt[runs][g][k])
        used = np.flatnonzero(np.any(V != 0.0, axis=0))
        return V[:, used]

    @property
    def s_c(self) -> np.ndarray:
        """(n,) s minus its run mean (cached)."""
        if not hasattr(self, "_s_c"):
            sm = np.add.reduceat(self.s_mm, self.starts) / self.counts
            self._s_c = self.s_mm - sm[self.run]
            self._sss = np.add.reduceat(self._s_c**2, self.starts)
        return self._s_c

    @property
    def sss(self) -> np.ndarray:
        self.s_c
        return self._sss

    @property
    def nuisance_per_run(self) -> np.ndarray:
        """(R,) int nuisance parameters of each run: 2 per line run, 1 per path run, plus 1 for a
        drift in time (:meth:`with_drift`)."""
        out = np.where(self.run_line, 2, 1)
        if self._drift is not None:
            out = out + self._drift[2].astype(int)
        return out

    @property
    def n_nuisance(self) -> int:
        """Number of nuisance parameters (:attr:`nuisance_per_run` summed)."""
        return int(np.sum(self.nuisance_per_run))

    def axis_pos(self, axis: str) -> np.ndarray:
        return self.pos_mm[:, AXES.index(axis)]

    def component_rows(self, comp: str) -> np.ndarray:
        """(n,) bool, the straightness rows of component ``comp``."""
        return self.component == comp

    def run_rows(self, run_mask: np.ndarray) -> np.ndarray:
        """(n,) bool rows of the runs where run_mask (R,) is True."""
        return run_mask[self.run]
