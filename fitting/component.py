"""Per-component straightness fits from all runs jointly.

Data model (contracts §1, ISO 230-1)
------------------------------------
For a straightness component ``PQ`` (e.g. ``'XZ'`` = δz(x)) every run r measures, at moving-axis
positions p (mm),

    e_i = f(p_i) + a_r + b_r * p_i + noise_i        (um)

where f is the component's shape and ``a_r + b_r p`` the unknown straight line of the run's
instrument set-up (the contract writes it ``a + b s`` with s the distance from the run's first
point; that is the same family of lines). Forward and reverse passes of a run share its line.
Because every run carries its own line, f is only determined modulo a straight line: every fit
here reports f *against its least-squares reference line over the measured positions* (ISO
230-1:2012 §3.4.6), and the per-run lines (``setup_lines``, rows ``(a_r um, b_r um/mm)``) absorb
the rest, so ``e ≈ f(p) + a_r + b_r p`` with the reported f and lines.

The set-up lines are estimated *jointly* with the shape (one least-squares problem
``[shape basis | per-run (1, p) columns]``), never by detrending each run alone: detrending a
run alone removes the shape's own line over that run's stretch of travel, which is wrong as soon
as runs cover different stretches (a long X axis measured in overlapping set-ups) and biased
whenever a run has missing points.

Methods are registered in :data:`METHODS` (name -> fitter, see :func:`register_method`); the four
built-in ones live in :mod:`fitting.methods`.

Noise
-----
``ComponentFit.noise_um`` is the measurement-noise standard deviation estimated from the data by
the joint penalised spline of method ``lsq`` (GCV-chosen smoothing), as
``sqrt(RSS / (n - tr H))`` with ``tr H`` the effective degrees of freedom of shape plus set-up
lines (Wahba 1990, §4.7; Ruppert, Wand & Carroll 2003, §3.14). It is the same for every method:
the noise floor is a property of the data, not of the model, and the methods' own residuals are
not noise estimates (``poly7`` misfits the shape, ``linear`` and ``bspline`` interpolate). As a
cross-check ``stats['noise_replicate_um']`` is the pooled within-run scatter of points taken at
the same target (forward vs reverse passes, repeated passes), which needs no model but also
contains any reversal (backlash) effect; it is NaN when no target is repeated within a run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ._ppoly import PiecewisePoly

__all__ = [
    "ComponentData",
    "ComponentFit",
    "FitterOutput",
    "METHODS",
    "register_method",
    "fit_component",
    "COMPONENTS",
    "TARGET_TOL_MM",
    "TARGET_TOL_REL",
    "target_tolerance_mm",
    "MIN_RUN_DISTINCT_POSITIONS",
]

#: The six straightness components, moving axis then deviation direction (contracts §2).
COMPONENTS = ("XY", "XZ", "YX", "YZ", "ZX", "ZY")

#: Positions closer than this are the same target (mm). Targets are *commanded* positions, so
#: repeated targets agree to the writer's float formatting; 0.01 mm is far below any practical
#: straightness target spacing (>= 1 mm) and far above formatting noise.
TARGET_TOL_MM = 0.01
#: ... or closer than this fraction of the positions' span. A tool that writes the position it
#: reached (scattered by 0.05 mm about each target) made every reading its own target and knot:
#: knots 0.001 mm apart between gaps of 500 mm on a 6.5 m axis left the curvature penalty not
#: numerically positive definite (``fit`` refused the machine) and the diagnosis' noise at
#: 1.6-5.5x the laser's. Targets of a straightness run are a few % of the travel apart (ISO 230-2: five per
#: metre at least, so 20 % of a 1 m travel), and 0.01 % (1.4 mm on a 14 m axis) merges no two of
#: them; at 0.1 % the paper machine's B-spline fit changed (14 mm on its 14.3 m X axis).
TARGET_TOL_REL = 1e-4


def target_tolerance_mm(p_mm: np.ndarray, tol_mm: float = TARGET_TOL_MM, run: np.ndarray | None = None) -> float:
    """Positions of ``p_mm`` (n,) closer than this (mm) are one target: ``tol_mm``, or
    :data:`TARGET_TOL_REL` of their span if larger, or, given each position's ``run`` (n,), the
    scatter of the runs' readings about their targets if larger still
    (:func:`scatter_tolerance_mm`)."""
    base = max(float(tol_mm), TARGET_TOL_REL * float(np.ptp(p_mm)) if np.size(p_mm) else 0.0)
    return base if run is None else scatter_tolerance_mm(p_mm, run, base)


#: A run's readings of one target, written as the positions reached, are one target only where
#: their scatter is at least this many times smaller than the run's target spacing: merged to
#: their centre, a reading moves by under 1/20 of a spacing, which on a straightness slope of
#: 100 um/m and targets 20 mm apart (ISO 230-2: 5 per metre at least) is 0.1 um, while the
#: scatter it removes, readings 0.01-0.06 mm about targets 17 mm apart, made one run's 14
#: targets 28 (the random sweep's seed 25, tests/foreign_fuzz.py).
SCATTER_SEPARATION = 20.0


def scatter_tolerance_mm(p_mm: np.ndarray, run: np.ndarray, base_mm: float) -> float:
    """The target tolerance (mm) of positions ``p_mm`` (n,) of runs ``run`` (n,): ``base_mm``, or
    the largest step between one run's readings of one target where some run's readings scatter
    about its targets by more than ``base_mm``.

    A run visits each of its targets once per pass, so its sorted position steps fall in two
    groups: the scatter between passes at one target and the spacing between targets. A run's
    scatter counts where its largest step ratio (steps floored at ``base_mm``) is at least
    :data:`SCATTER_SEPARATION`, the steps below it exceed ``base_mm``, and most of the groups
    it forms hold two readings or more (a one-pass run with two close targets forms one pair
    among singletons). Runs are judged one at a time: targets of different runs may interleave
    at any distance (the paper machine's cutting and no-load runs), so the result never exceeds
    1 / :data:`SCATTER_SEPARATION` of the smallest target spacing of any run."""
    p = np.asarray(p_mm, dtype=float)
    r = np.asarray(run)
    tol, spacing = float(base_mm), np.inf
    for label in np.unique(r):  # one pass per run, not per point
        d = np.diff(np.sort(p[r == label]))
        ds = np.sort(d)
        above = ds[ds > base_mm]
        if not above.size:
            continue
        t = _run_scatter_mm(d, ds, base_mm)
        if t is None:
            spacing = min(spacing, float(above[0]))
            continue
        tol = max(tol, t)
        spacing = min(spacing, float(ds[ds > t][0]))
    return float(base_mm) if tol <= base_mm else max(float(base_mm), min(tol, spacing / SCATTER_SEPARATION))


def _run_scatter_mm(d: np.ndarray, ds: np.ndarray, base_mm: float) -> float | None:
    """One run's scatter about its targets (mm) from its position steps ``d`` (m,) in position
    order and the same sorted ``ds``, or None where its steps do not split into scatter and
    spacing (:func:`scatter_tolerance_mm`)."""
    if ds.size < 2:
        return None
    ratio = ds[1:] / np.maximum(ds[:-1], base_mm)
    k = int(np.argmax(ratio))
    if ratio[k] < SCATTER_SEPARATION or ds[k] <= base_mm:
        return None
    t = float(ds[k])
    sizes = np.diff(np.flatnonzero(np.concatenate([[True], d > t, [True]])))
    if sizes.size < MIN_RUN_DISTINCT_POSITIONS or np.mean(sizes >= 2) <= 0.5:
        return None
    return t


#: A run needs this many distinct positions: two are absorbed by its own set-up line, so a run
#: with fewer carries no information about the shape.
MIN_RUN_DISTINCT_POSITIONS = 3


# ---------------------------------------------------------------------------------- data
@dataclass(frozen=True)
class ComponentData:
    """Measured points of one straightness component, all runs.

    Parameters
    ----------
    position_mm : (n,) float
        Moving-axis position of each point, mm (any origin, any sign, any spacing).
    error_um : (n,) float
        Measured deviation along the component's direction, um (set-up line included).
    run : (n,) int
        Run (instrument set-up) group index of each point; any integers.
    forward : (n,) bool
        True for points taken on a forward pass, False for reverse.
    name : str
        Component name for messages, e.g. ``'XZ'``.
    """

    position_mm: np.ndarray
    error_um: np.ndarray
    run: np.ndarray
    forward: np.ndarray
    name: str = "?"

    def __post_init__(self):
        p = np.asarray(self.position_mm, dtype=float)
        e = np.asarray(self.error_um, dtype=float)
        r = np.asarray(self.run)
        f = np.asarray(self.forward)
        for label, arr in (("position_mm", p), ("error_um", e), ("run", r), ("forward", f)):
            if arr.ndim != 1:
                raise ValueError(f"component {self.name}: {label} must be 1-D, got shape {arr.shape}")
        n = p.size
        for label, arr in (("error_um", e), ("run", r), ("forward", f)):
            if arr.size != n:
                raise ValueError(
                    f"component {self.name}: {label} has {arr.size} entries, position_mm has {n}"
                )
        for label, arr in (("position_mm", p), ("error_um", e)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(
                    f"component {self.name}: {label} is not finite at index {int(bad[0])} "
                    f"(value {arr[bad[0]]!r}; {bad.size} such points)"
                )
        if r.size and not np.issubdtype(r.dtype, np.integer):
            raise ValueError(f"component {self.name}: run must be integer group indices, got {r.dtype}")
        object.__setattr__(self, "position_mm", p)
        object.__setattr__(self, "error_um", e)
        object.__setattr__(self, "run", r.astype(np.int64))
        object.__setattr__(self, "forward", f.astype(bool))

    @property
    def n(self) -> int:
        return self.position_mm.size


def cluster_positions(p_mm: np.ndarray, tol_mm: float = TARGET_TOL_MM, run: np.ndarray | None = None):
    """Group positions into targets: sorted positions closer than ``tol_mm`` (or
    :data:`TARGET_TOL_REL` of their span, or, given each position's ``run`` (n,), the scatter of
    one run's readings about its targets: :func:`target_tolerance_mm`) chain into one.

    Returns ``(gid (n,) int, centres_mm (G,) increasing)``, centres being the group means.
    """
    order = np.argsort(p_mm, kind="stable")
    ps = p_mm[order]
    new = np.concatenate([[True], np.diff(ps) > target_tolerance_mm(p_mm, tol_mm, run)])
    gs = np.cumsum(new) - 1
    gid = np.empty_like(gs)
    gid[order] = gs
    G = int(gs[-1]) + 1 if gs.size else 0
    centres = np.bincount(gid, weights=p_mm, minlength=G) / np.bincount(gid, minlength=G)
    return gid, centres


class Prepared:
    """Component data sorted by run, with the per-run line projection used by every method.

    Attributes: ``p`` (n,) mm, ``y`` (n,) um, ``forward`` (n,), ``rid`` (n,) 0..R-1 (runs sorted
    by label), ``labels`` (R,), ``starts`` (R,), ``counts`` (R,), ``order`` (n,) (index into the
    caller's arrays), ``name``, ``gid``/``centres_mm`` (targets, :func:`cluster_positions`).
    """

    def __init__(self, data: ComponentData, tol_mm: float = TARGET_TOL_MM):
        self.name = data.name
        labels, rid = np.unique(data.run, return_inverse=True)
        order = np.argsort(rid, kind="stable")
        self.order = order
        self.rid = rid[order]
        self.labels = labels
        self.p = data.position_mm[order]
        self.y = data.error_um[order]
        self.forward = data.forward[order]
        self.R = labels.size
        self.counts = np.bincount(self.rid, minlength=self.R)
        self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]])
        self.tol_mm = tol_mm
        if self.p.size:
            self.gid, self.centres_mm = cluster_positions(self.p, tol_mm, self.rid)
        else:
            self.gid, self.centres_mm = np.zeros(0, int), np.zeros(0)
        self.n_targets = self.centres_mm.size
        # per-run centred positions
        if self.p.size:
            self.p_mean = np.add.reduceat(self.p, self.starts) / self.counts
            self.pc = self.p - self.p_mean[self.rid]
            self.spp = np.add.reduceat(self.pc**2, self.starts)
        self.lo = float(self.p.min()) if self.p.size else np.nan
        self.hi = float(self.p.max()) if self.p.size else np.nan

    @property
    def n(self) -> int:
        return self.p.size

    def run_distinct_positions(self) -> np.ndarray:
        """(R,) number of distinct targets per run."""
        key = np.unique(self.rid * (self.n_targets + 1) + self.gid)
        return np.bincount(key // (self.n_targets + 1), minlength=self.R)

    def run_lines(self, Y: np.ndarray):
        """Per-run least-squares lines of Y (n,) or (n, k) against p.

        Returns ``(mean (R,[k]), slope (R,[k]))`` with the line ``mean + slope * (p - p_mean_r)``.
        """
        cnt = self.counts if Y.ndim == 1 else self.counts[:, None]
        ym = np.add.reduceat(Y, self.starts, axis=0) / cnt
        pc = self.pc if Y.ndim == 1 else self.pc[:, None]
        spp = self.spp if Y.ndim == 1 else self.spp[:, None]
        slope = np.add.reduceat(pc * Y, self.starts, axis=0) / spp
        return ym, slope

    def detrend(self, Y: np.ndarray) -> np.ndarray:
        """Residual of Y (n,) or (n, k) after each run's own least-squares line (projection M)."""
        ym, slope = self.run_lines(Y)
        pc = self.pc if Y.ndim == 1 else self.pc[:, None]
        return Y - ym[self.rid] - slope[self.rid] * pc

    def require(self, method: str, min_targets: int) -> None:
        """Raise ValueError unless the component has ``min_targets`` distinct positions."""
        if self.n_targets < min_targets:
            raise ValueError(
                f"component {self.name}: method {method!r} needs at least {min_targets} distinct "
                f"positions, got {self.n_targets} ({self.n} points in {self.R} runs)"
            )


# ---------------------------------------------------------------------------------- registry
@dataclass
class FitterOutput:
    """What a method returns: the shape (any line; removed afterwards), its parameter count
    (effective degrees of freedom for penalised fits, excluding the line), method details for
    ``stats``, and optionally the noise estimate if the method computed the joint smoother."""

    shape: PiecewisePoly
    n_params: float
    info: dict = field(default_factory=dict)
    noise_um: float | None = None


Fitter = Callable[..., FitterOutput]

#: name -> fitter(prepared: Prepared, **params) -> FitterOutput. A new method is one function.
METHODS: dict[str, Fitter] = {}


def register_method(name: str):
    """Decorator registering ``fitter(prepared, **params) -> FitterOutput`` under ``name``."""

    def deco(fn: Fitter) -> Fitter:
        METHODS[name] = fn
        return fn

    return deco


# ---------------------------------------------------------------------------------- result
@dataclass(eq=False)
class ComponentFit:
    """A fitted straightness component.

    Attributes
    ----------
    name : str
        Component, e.g. ``'XZ'``.
    method : str
        Registered method name.
    params : dict
        Method parameters as given (JSON-serialisable).
    shape : PiecewisePoly
        f against its least-squares line over the measured positions, um of position mm.
    travel_mm : (float, float)
        Measured travel (lo, hi), mm.
    setup_lines : (R, 2) ndarray
        Per-run set-up lines, rows ``(a_r um, b_r um/mm)`` with ``e ≈ f(p) + a_r + b_r p``.
    run_labels : (R,) ndarray of int
        The ``run`` group index each row of ``setup_lines`` belongs to.
    noise_um : float
        Estimated measurement noise standard deviation, um (module docstring).
    stats : dict
        ``n_points, n_runs, n_targets, n_params, n_knots (breakpoints of the stored piecewise
        polynomial), rms_residual_um, max_residual_um,
        residual_sd_um, straightness_um, noise_replicate_um, warnings`` plus method details.
    """

    name: str
    method: str
    params: dict
    shape: PiecewisePoly
    travel_mm: tuple[float, float]
    setup_lines: np.ndarray
    run_labels: np.ndarray
    noise_um: float
    stats: dict

    def evaluate(self, p_mm) -> np.ndarray:
        """f(p) in um at positions p_mm (any shape). Outside the travel the end value is held."""
        return self.shape(p_mm)

    __call__ = evaluate

    def residual_um(self, data: ComponentData) -> np.ndarray:
        """(n,) measured minus model (shape + the run's set-up line), um, in ``data``'s order.

        Runs of ``data`` not in ``run_labels`` raise ValueError.
        """
        idx = np.searchsorted(self.run_labels, data.run)
        idx = np.clip(idx, 0, self.run_labels.size - 1)
        bad = self.run_labels[idx] != data.run
        if np.any(bad):
            raise ValueError(f"component {self.name}: run {int(data.run[bad][0])} was not fitted")
        a, b = self.setup_lines[idx, 0], self.setup_lines[idx, 1]
        return data.error_um - self.shape(data.position_mm) - a - b * data.position_mm

    def to_dict(self) -> dict:
        """JSON-serialisable dict; :meth:`from_dict` restores it exactly."""
        return {
            "name": self.name,
            "method": self.method,
            "params": jsonable(self.params),
            "shape": self.shape.to_dict(),
            "travel_mm": [float(self.travel_mm[0]), float(self.travel_mm[1])],
            "setup_lines": np.asarray(self.setup_lines, float).tolist(),
            "run_labels": [int(v) for v in self.run_labels],
            "noise_um": float(self.noise_um),
            "stats": jsonable(self.stats),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "ComponentFit":
        return cls(
            name=d["name"],
            method=d["method"],
            params=dict(d["params"]),
            shape=PiecewisePoly.from_dict(d["shape"]),
            travel_mm=(float(d["travel_mm"][0]), float(d["travel_mm"][1])),
            setup_lines=np.asarray(d["setup_lines"], dtype=float).reshape(-1, 2),
            run_labels=np.asarray(d["run_labels"], dtype=np.int64),
            noise_um=float(d["noise_um"]),
            stats=dict(d["stats"]),
        )

    def __eq__(self, other) -> bool:
        if not isinstance(other, ComponentFit):
            return NotImplemented
        return self.to_dict() == other.to_dict()


def jsonable(v):
    """``v`` with numpy types turned into Python ones and non-finite floats into ``None``.

    Model artefacts are strict JSON (no NaN/inf): an undefined statistic, e.g. the replicate
    noise of a component measured in one pass only, is stored as null.
    """
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    return v


# ---------------------------------------------------------------------------------- fitting
def replicate_noise_um(prep: Prepared) -> tuple[float, int]:
    """Pooled within-run scatter at repeated targets: ``(sigma um, degrees of freedom)``.

    Points of one run at one target share the run's line, so their scatter is measurement
    noise (plus any reversal effect between forward and reverse passes). NaN, 0 if no target is
    repeated within a run.
    """
    s2, dof = within_group_variance(prep.rid.astype(np.int64) * (prep.n_targets + 1) + prep.gid, prep.y)
    return float(np.sqrt(s2)), dof


def within_group_variance(key: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """``(variance, degrees of freedom)`` of ``y`` (n,) about the mean of its group, the groups
    given by ``key`` (n,), pooled: sum of squares over sum(count - 1). (nan, 0) where no group
    holds two values (the replicate noise of :func:`replicate_noise_um` and of the diagnosis'
    shapes, ``diagnosis.shapes.build_shapes``)."""
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    dof = int(np.sum(cnt - 1))
    if dof == 0:
        return float("nan"), 0
    mean = np.bincount(inv, weights=y) / cnt
    return float(np.sum((y - mean[inv]) ** 2)) / dof, dof


def fit_component(data: ComponentData, method: str = "lsq", **params) -> ComponentFit:
    """Fit one straightness component from all its runs jointly.

    Parameters
    ----------
    data : ComponentData
        All points of the component (every run, both passes).
    method : str
        A key of :data:`METHODS`: ``'lsq'`` (GCV penalised cubic spline, default), ``'bspline'``
        (the seed paper's algorithm), ``'poly7'``, ``'linear'``, or a registered one.
    **params
        Method parameters (see each fitter in :mod:`fitting.methods`).

    Returns
    -------
    ComponentFit

    Raises
    ------
    ValueError
        Unknown method; too few distinct positions for the method; a run with fewer than
        :data:`MIN_RUN_DISTINCT_POSITIONS` distinct positions; non-finite data (names the index).
    """
    from . import methods as _methods  # noqa: F401  (registers the built-in methods)

    if method not in METHODS:
        raise ValueError(f"unknown fitting method {method!r}; known: {sorted(METHODS)}")
    tol = float(params.pop("target_tol_mm", TARGET_TOL_MM))
    prep = Prepared(data, tol)
    if prep.n == 0:
        raise ValueError(f"component {data.name}: no points")
    nd = prep.run_distinct_positions()
    few = np.flatnonzero(nd < MIN_RUN_DISTINCT_POSITIONS)
    if few.size:
        r = few[0]
        raise ValueError(
            f"component {data.name}: run {int(prep.labels[r])} has {int(nd[r])} distinct positions "
            f"({int(prep.counts[r])} points); a run needs at least {MIN_RUN_DISTINCT_POSITIONS} "
            f"(two are absorbed by its set-up line)"
        )
    warnings = []
    has_fwd = np.bincount(prep.rid, weights=prep.forward.astype(float), minlength=prep.R) > 0
    has_rev = np.bincount(prep.rid, weights=(~prep.forward).astype(float), minlength=prep.R) > 0
    for r in np.flatnonzero(~(has_fwd & has_rev)):
        warnings.append(
            f"component {data.name}: run {int(prep.labels[r])} has a "
            f"{'forward' if has_fwd[r] else 'reverse'} pass only (its set-up line is still estimable)"
        )

    out = METHODS[method](prep, **params)
    if out.noise_um is None:
        out.noise_um = METHODS["lsq"](prep).noise_um

    return _finish(prep, data, method, params, out, warnings)


def _finish(prep, data, method, params, out: FitterOutput, warnings) -> ComponentFit:
    """Express the shape against its LS line at the measured positions; per-run lines; stats."""
    fp = out.shape(prep.p)
    pm = prep.p.mean()
    pc = prep.p - pm
    spp = float(pc @ pc)
    beta = float(pc @ fp) / spp if spp > 0 else 0.0
    alpha = float(fp.mean()) - beta * pm
    shape = out.shape.minus_line(alpha, beta)
    fp = shape(prep.p)
    z = prep.y - fp
    ym, slope = prep.run_lines(z)
    setup = np.column_stack([ym - slope * prep.p_mean, slope])
    resid = z - ym[prep.rid] - slope[prep.rid] * prep.pc
    n, R = prep.n, prep.R
    dof = n - 2 * R - out.n_params
    rss = float(resid @ resid)
    sig_rep, dof_rep = replicate_noise_um(prep)
    ft = shape(prep.centres_mm)
    stats = {
        "n_points": int(n),
        "n_runs": int(R),
        "n_targets": int(prep.n_targets),
        "n_params": float(out.n_params),
        "n_knots": int(shape.breaks_mm.size),
        "rms_residual_um": float(np.sqrt(rss / n)),
        "max_residual_um": float(np.max(np.abs(resid))),
        "residual_sd_um": float(np.sqrt(rss / dof)) if dof > 0 else float("nan"),
        "straightness_um": float(ft.max() - ft.min()),
        "noise_replicate_um": sig_rep,
        "noise_replicate_dof": int(dof_rep),
        "warnings": list(warnings),
    }
    stats.update(out.info)
    return ComponentFit(
        name=data.name,
        method=method,
        params=jsonable(params),
        shape=shape,
        travel_mm=(prep.lo, prep.hi),
        setup_lines=setup,
        run_labels=prep.labels.astype(np.int64),
        noise_um=float(out.noise_um),
        stats=stats,
    )
