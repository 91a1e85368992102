"""Reproduction of the seed paper (Feng et al. 2015) on a simulated machine like theirs.

Protocol (docs/seed-paper.md), everything from *measured* data (the simulator's truth is never
read here, as for any fitting code):

1. Machine: :func:`simulator.paper_machine` (travel X 14 300, Y 3 000, Z 2 500 mm; the paper's
   P-V straightness per component), straightness only (no effects beyond the paper's model).
2. Straightness campaign (:func:`paper_plan`): one bidirectional run per component at
   mid-travel of the two other axes, 20 °C. The X components are measured twice, as in the
   paper: no-load over the full 14 300 mm, and on the 13 000 mm guide surface machined on the
   machine (``condition = cutting``, the middle 13000/14300 of the travel); the model takes the
   X components from the machined surface (paper §2: the goal is straight workpieces).
3. Model: each method of :data:`METHODS`; ``bspline`` with the tolerance of :data:`EPS_UM`.
4. Validation: the diagonal of the machined XY rectangle (X over the machined 13 000 mm, Y over
   its full travel, Z at mid-travel), points every 240 mm along the diagonal (the paper's slide),
   measured in X, Y and Z on the machined surface (one pass each). Before = straightness of the
   measured profile; after = measured minus the model's prediction, set-up line removed.

Reference line of the diagonal residual (Table 1): against the least-squares line the mean of
a residual is zero by construction, yet the paper's Table 1 has means of 0.4-16.4 um. Its
numbers are consistent with a slide measurement referred to its *end points* (zero at the
first point, the line through the two end points: ISO 230-1 §3.4.5 allows either line), so
Table 1 here uses the end-point line; the before/after P-V of the validation use the
least-squares line (ISO 230-1 §3.4.6), as do the per-component straightness values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from datetime import datetime

import numpy as np

import fitting
from fitting import PiecewisePoly, SpatialModel, straightness_ls, table1_stats

__all__ = [
    "METHODS",
    "PAPER_COMPONENTS",
    "PAPER_TABLE1",
    "PAPER_VALIDATION",
    "EPS_UM",
    "ReproductionSetting",
    "paper_plan",
    "simulate",
    "fit_models",
    "component_table",
    "validate_diagonal",
    "smoothness",
    "servo_lag_um",
    "run",
]

#: Methods compared, in the paper's order plus this project's default.
METHODS = ("bspline", "poly7", "linear", "lsq")

#: Paper, results per component: (uncompensated straightness um, residual after model um).
PAPER_COMPONENTS: dict[str, tuple[float, float]] = {
    "XZ": (200.0, 8.3), "XY": (79.0, 4.8), "YZ": (52.0, 2.8),
    "YX": (25.0, 2.4), "ZX": (20.0, 1.6), "ZY": (35.0, 2.2),
}
#: Paper, section 3: diagonal error before -> after B-spline compensation, um.
PAPER_VALIDATION: dict[str, tuple[float, float]] = {"X": (41.0, 3.6), "Y": (91.0, 8.0), "Z": (160.0, 7.9)}
#: Paper, Table 1: (method, direction) -> (fluctuation P-V um, mean um, mean square deviation um^2).
PAPER_TABLE1: dict[tuple[str, str], tuple[float, float, float]] = {
    ("bspline", "Z"): (7.9, 0.4, 5.8), ("poly7", "Z"): (37.9, 16.4, 98.2), ("linear", "Z"): (27.5, 9.9, 55.5),
    ("bspline", "Y"): (8.0, 0.5, 5.2), ("poly7", "Y"): (46.4, 6.4, 195.3), ("linear", "Y"): (24.6, 3.8, 51.7),
    ("bspline", "X"): (3.6, 0.4, 1.2), ("poly7", "X"): (20.3, 10.7, 41.8), ("linear", "X"): (15.1, 3.3, 21.0),
}

#: Paper's B-spline tolerance for δz(x) (§2: 9 um; achieved 8.3 um). The paper states no tolerance
#: for the other components; each gets the tolerance standing in the same ratio (9/8.3) to the
#: residual the paper reports for it, e.g. ZX 1.6 um * 9/8.3 = 1.73 um.
PAPER_EPS_XZ_UM = 9.0
EPS_UM: dict[str, float] = {
    c: round(PAPER_EPS_XZ_UM * r / PAPER_COMPONENTS["XZ"][1], 2) for c, (_, r) in PAPER_COMPONENTS.items()
}

#: The paper's cutting test machined a 13 000 mm guide surface on the 14 300 mm X axis.
MACHINED_LENGTH_MM = 13000.0
#: Paper §3: diagonal straightness with a 240 mm slide.
DIAGONAL_SPACING_MM = 240.0
#: Paper's cutting feed for horizontal faces (Ø200 mm cutter), mm/min.
PAPER_FEED_MM_PER_MIN = 1000.0
#: Position-loop gain of a Fanuc servo, 1/s (parameter 1825 default 3000 in 0.01/s): the
#: following error of a first-order position loop to a step Δv of the commanded velocity
#: settles at Δv / Kv.
SERVO_KV_PER_S = 30.0
#: Fanuc's native straightness compensation: 4 points, 3 line segments per axis (seed paper §1).
FANUC_NATIVE_POINTS = 4
#: A breakpoint derivative jump below this fraction of the component's scale counts as
#: continuous (float round-off of the piecewise-polynomial conversion is ~1e-12 relative).
CONTINUITY_RTOL = 1e-7

_AX = {"X": 0, "Y": 1, "Z": 2}


@dataclass(frozen=True)
class ReproductionSetting:
    """Knobs of one reproduction run.

    seed : drives the machine (noise, shape seed) and the measurement.
    x_source : 'cutting' (paper: the machined guide surface) or 'no_load' (spindle reflector).
    eps_um : bspline tolerance per component (default :data:`EPS_UM`); a float applies to all.
    diagonal_spacing_mm : point spacing along the validation diagonal.
    n_targets : straightness targets per run, per moving axis (None = simulator default: about
        one per 250 mm, at least 25).
    methods : the methods compared.
    noise_um : measurement noise sigma, um (None = drawn by ``paper_machine``, U(0.5, 1.0)); the
        floor of every residual on the diagonal (P-V of n Gaussian points ~ 4.5 sigma at n = 56).
    linear_table_points : sizes of the equally spaced piecewise-linear tables evaluated as a
        check of what the paper's 'piecewise linear' was (Fanuc's native table has 4 points).
    """

    seed: int = 1
    x_source: str = "cutting"
    eps_um: float | dict | None = None
    diagonal_spacing_mm: float = DIAGONAL_SPACING_MM
    n_targets: dict | None = None
    methods: tuple = METHODS
    noise_um: float | None = None
    linear_table_points: tuple = (FANUC_NATIVE_POINTS, 8, 16, 32)

    def eps_for(self, component: str) -> float:
        if self.eps_um is None:
            return EPS_UM[component]
        if isinstance(self.eps_um, dict):
            return float(self.eps_um[component])
        return float(self.eps_um)


# ---------------------------------------------------------------------------------- simulation
def paper_plan(spec, setting: ReproductionSetting = ReproductionSetting()):
    """The paper's campaign on ``spec`` (module docstring, steps 2 and 4) as a simulator Plan."""
    from simulator import COMPONENTS, Plan, RunPlan, straightness_run
    from simulator.plan import INSTRUMENT_SURFACE

    lx = spec.length_mm("X")
    cut_frac = min(MACHINED_LENGTH_MM / lx, 1.0)
    edge = (1.0 - cut_frac) / 2.0
    nt = setting.n_targets or {}
    runs = []
    for c in COMPONENTS:
        runs.append(straightness_run(spec, c, f"S-{c}-no_load", n_targets=nt.get(c[0])))
        if c[0] == "X":
            n_cut = None if c[0] not in nt else max(int(round(nt["X"] * cut_frac)), 5)
            runs.append(straightness_run(spec, c, f"S-{c}-cutting", span_frac=(edge, 1.0 - edge),
                                         condition="cutting", n_targets=n_cut))
    (x0, x1), (y0, y1), (z0, z1) = (spec.travel_mm[a] for a in "XYZ")
    start = (x0 + edge * lx, y0, round((z0 + z1) / 2.0, 3))
    end = (x1 - edge * lx, y1, start[2])
    length = math.dist(start, end)
    targets = tuple(np.arange(0.0, length + 1e-9, setting.diagonal_spacing_mm) / length)
    for d in "XYZ":
        runs.append(RunPlan(f"D-XY-{d}", "diagonal", "XY", d, start, end, len(targets), targets,
                            condition="cutting", bidirectional=False, instrument=INSTRUMENT_SURFACE))
    return Plan(spec.machine_id, 1, 0.0, datetime.fromisoformat(spec.epoch), tuple(runs))


def simulate(setting: ReproductionSetting = ReproductionSetting()):
    """Simulate the paper machine and measure :func:`paper_plan`: ``(spec, columns)``, columns
    the v1 columns as numpy arrays."""
    from simulator import measure, paper_machine

    spec = paper_machine(np.random.default_rng([setting.seed, 1]))
    if setting.noise_um is not None:
        spec = replace(spec, noise_um=float(setting.noise_um))
    plan = paper_plan(spec, setting)
    table = measure(spec, plan, np.random.default_rng([setting.seed, 2]))
    return spec, {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}


# ---------------------------------------------------------------------------------- fitting
def _straightness_rows(columns, component: str, condition: str) -> np.ndarray:
    return np.flatnonzero((columns["test"] == "straightness") & (columns["axis"] == component[0])
                          & (columns["direction"] == component[1]) & (columns["condition"] == condition))


def _source(component: str, setting: ReproductionSetting) -> str:
    return setting.x_source if component[0] == "X" else "no_load"


def fit_models(columns, setting: ReproductionSetting = ReproductionSetting()) -> dict:
    """Fit every method: ``{method: SpatialModel}``, each component from its source runs.

    Each component is fitted alone (``fitting.fit_machine`` on its rows), so that ``bspline``
    gets its own tolerance per component.
    """
    out = {}
    for m in setting.methods:
        comps = {}
        for c in fitting.COMPONENTS:
            idx = _straightness_rows(columns, c, _source(c, setting))
            if idx.size == 0:
                raise ValueError(f"no straightness rows for component {c} with condition {_source(c, setting)!r}")
            sub = {k: v[idx] for k, v in columns.items()}
            params = {"eps_um": setting.eps_for(c)} if m == "bspline" else {}
            comps[c] = fitting.fit_machine(sub, m, **params).components[c]
        out[m] = SpatialModel(comps)
    return out


def measured_profile(columns, component: str, condition: str):
    """Target averages of a component's runs (forward and reverse averaged), each run's own
    least-squares line removed: ``(position_mm (G,), error_um (G,))``, increasing positions."""
    idx = _straightness_rows(columns, component, condition)
    centres, avg, _ = fitting.evaluate.run_detrended_target_means(
        columns[f"{component[0].lower()}_mm"][idx], columns["error_um"][idx], columns["run_id"][idx])
    return centres, avg


def component_table(columns, models: dict, setting: ReproductionSetting = ReproductionSetting()) -> list[dict]:
    """Per component: uncompensated straightness of the measured profile (um, LS line) from the
    model's source runs and from the X no-load runs, and per method the model residual at the
    measured points (max |measured - model| and its P-V, um), next to the paper's values."""
    rows = []
    for c in fitting.COMPONENTS:
        src = _source(c, setting)
        p, e = measured_profile(columns, c, src)
        row = {"component": c, "source": src, "uncompensated_um": straightness_ls(p, e),
               "paper_uncompensated_um": PAPER_COMPONENTS[c][0], "paper_residual_um": PAPER_COMPONENTS[c][1],
               "methods": {}}
        if c[0] == "X":
            pn, en = measured_profile(columns, c, "no_load")
            row["uncompensated_no_load_um"] = straightness_ls(pn, en)
        for m, model in models.items():
            f = model.components[c]
            r = e - f(p)
            b, a = np.polyfit(p, r, 1)
            r = r - a - b * p
            d = {"max_residual_um": float(np.max(np.abs(r))), "residual_pv_um": float(r.max() - r.min()),
                 "max_point_residual_um": float(f.stats["max_residual_um"]), "n_breakpoints": int(f.stats["n_knots"])}
            if m == "bspline":
                d["eps_um"] = float(f.stats["eps_um"])
                d["n_control_points"] = int(f.stats["n_control_points"])
            row["methods"][m] = d
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------- validation
def _endpoint_detrend(s, r):
    return r - r[0] - (r[-1] - r[0]) * (s - s[0]) / (s[-1] - s[0])


def _ls_detrend(s, r):
    b, a = np.polyfit(s, r, 1)
    return r - a - b * s


def validate_diagonal(columns, models: dict) -> dict:
    """Diagonal validation per direction X/Y/Z.

    Returns ``{direction: {'s_mm', 'before_um' (LS straightness of the measured profile),
    'methods': {m: {'after_um' (LS straightness of measured - predicted), 'reduction',
    'table1' (table1_stats of the end-point-detrended residual), 'residual_um' (end-point
    detrended, per point), 'residual_ls_um'}}}}``.
    """
    out = {}
    for d in "XYZ":
        idx = np.flatnonzero((columns["test"] == "diagonal") & (columns["direction"] == d)
                             & (columns["axis"] == "XY"))
        if idx.size == 0:
            raise ValueError(f"no XY diagonal measured in direction {d}")
        x, y, z = (columns[k][idx].astype(float) for k in ("x_mm", "y_mm", "z_mm"))
        e = columns["error_um"][idx].astype(float)
        order = np.argsort(x, kind="stable")
        x, y, z, e = x[order], y[order], z[order], e[order]
        s = np.hypot(x - x[0], y - y[0])
        before = straightness_ls(s, e)
        res = {"s_mm": s.tolist(), "n_points": int(s.size), "before_um": before,
               "paper_before_um": PAPER_VALIDATION[d][0], "paper_after_um": PAPER_VALIDATION[d][1],
               "methods": {}}
        for m, model in models.items():
            pred = model.predict(x, y, z)[_AX[d]]
            r = e - pred
            after = straightness_ls(s, r)
            rep = _endpoint_detrend(s, r)
            res["methods"][m] = {"after_um": after, "reduction": 1.0 - after / before,
                                 "table1": table1_stats(rep), "residual_um": rep.tolist(),
                                 "residual_ls_um": _ls_detrend(s, r).tolist()}
        out[d] = res
    return out


# ---------------------------------------------------------------------------------- smoothness
def _derivs_at(coef_row: np.ndarray, u: float, h: float, nmax: int = 2) -> np.ndarray:
    """Value and derivatives d^k f / dp^k (k = 0..nmax) of one piece (highest power first, in
    u = (p - x0)/h) at u; um / mm^k."""
    poly = np.poly1d(coef_row)
    out = []
    for k in range(nmax + 1):
        out.append(poly(u) / h**k)
        poly = poly.deriv()
    return np.array(out)


def breakpoint_jumps(shape: PiecewisePoly) -> np.ndarray:
    """(m-1, 3) jumps of f, f' (um/mm) and f'' (um/mm^2) at the interior breakpoints."""
    h = np.diff(shape.breaks_mm)
    c = shape.coef_um
    m = c.shape[0]
    if m < 2:
        return np.zeros((0, 3))
    left = np.array([_derivs_at(c[i], 1.0, h[i]) for i in range(m - 1)])
    right = np.array([_derivs_at(c[i + 1], 0.0, h[i + 1]) for i in range(m - 1)])
    return right - left


def smoothness(model: SpatialModel, feed_mm_per_min: float = PAPER_FEED_MM_PER_MIN,
               kv_per_s: float = SERVO_KV_PER_S) -> dict:
    """Continuity of the correction at the breakpoints of every component of a model.

    A jump Δf' (um/mm) of the correction's slope is, at feed F, a step Δv = Δf' * F of the
    correction's commanded velocity; a jump Δf'' a step Δa = Δf'' * F^2 of its acceleration.
    Returns per component and overall: ``max_slope_jump_um_per_m``, ``max_curvature_jump_um_per_m2``,
    ``velocity_step_um_per_s`` (at ``feed_mm_per_min``), ``servo_lag_um`` (:func:`servo_lag_um`),
    ``c1``, ``c2`` (continuity within :data:`CONTINUITY_RTOL` of the component's scale).
    """
    comps = {}
    for name, f in model.components.items():
        j = breakpoint_jumps(f.shape)
        span = f.shape.breaks_mm[-1] - f.shape.breaks_mm[0]
        scale = max(float(np.max(np.abs(f.shape.coef_um))), 1e-300)
        s1 = float(np.max(np.abs(j[:, 1]))) if j.size else 0.0
        s2 = float(np.max(np.abs(j[:, 2]))) if j.size else 0.0
        # jumps made dimensionless by the travel: |Δf'| L and |Δf''| L^2 against max |coef|
        c1 = s1 * span <= CONTINUITY_RTOL * scale
        c2 = c1 and s2 * span**2 <= CONTINUITY_RTOL * scale
        comps[name] = {"max_slope_jump_um_per_m": s1 * 1e3, "max_curvature_jump_um_per_m2": s2 * 1e6,
                       "n_breakpoints": int(f.shape.breaks_mm.size),
                       "velocity_step_um_per_s": s1 * feed_mm_per_min / 60.0,
                       "servo_lag_um": servo_lag_um(s1, feed_mm_per_min, kv_per_s),
                       "c1": bool(c1), "c2": bool(c2)}
    return {"components": comps,
            "max_slope_jump_um_per_m": max(v["max_slope_jump_um_per_m"] for v in comps.values()),
            "max_curvature_jump_um_per_m2": max(v["max_curvature_jump_um_per_m2"] for v in comps.values()),
            "max_velocity_step_um_per_s": max(v["velocity_step_um_per_s"] for v in comps.values()),
            "max_servo_lag_um": max(v["servo_lag_um"] for v in comps.values()),
            "c1": all(v["c1"] for v in comps.values()), "c2": all(v["c2"] for v in comps.values()),
            "feed_mm_per_min": feed_mm_per_min, "kv_per_s": kv_per_s}


def servo_lag_um(slope_jump_um_per_mm: float, feed_mm_per_min: float = PAPER_FEED_MM_PER_MIN,
                 kv_per_s: float = SERVO_KV_PER_S) -> float:
    """Following error (um) of a first-order position loop of gain ``kv_per_s`` after the
    correction's velocity steps by ``slope_jump * feed``: Δv / Kv (the transient's asymptote,
    an upper bound of the lag the breakpoint causes)."""
    return slope_jump_um_per_mm * (feed_mm_per_min / 60.0) / kv_per_s


def coarse_linear_model(model: SpatialModel, n_points: int = FANUC_NATIVE_POINTS) -> SpatialModel:
    """Piecewise-linear correction through ``n_points`` equally spaced points of each component
    of ``model`` (Fanuc's native straightness compensation: 4 points, 3 segments). The points
    are the model's values there: the best such a table can hold from the measured curve."""
    comps = {}
    for name, f in model.components.items():
        lo, hi = f.travel_mm
        xs = np.linspace(lo, hi, n_points)
        shape = PiecewisePoly.linear_interpolant(xs, f.shape(xs))
        comps[name] = fitting.ComponentFit(name, f"linear{n_points}", {}, shape, f.travel_mm,
                                           f.setup_lines, f.run_labels, f.noise_um, dict(f.stats))
    return SpatialModel(comps)


# ---------------------------------------------------------------------------------- driver
@dataclass
class Reproduction:
    """Everything :func:`run` computed (``figures`` is the JSON written next to the plots)."""

    setting: ReproductionSetting
    spec: object
    columns: dict
    models: dict
    figures: dict = field(default_factory=dict)


def run(setting: ReproductionSetting = ReproductionSetting()) -> Reproduction:
    """Simulate, fit every method, validate on the diagonal, measure smoothness."""
    spec, columns = simulate(setting)
    models = fit_models(columns, setting)
    comp_rows = component_table(columns, models, setting)
    diag = validate_diagonal(columns, models)
    smooth = {m: smoothness(mod) for m, mod in models.items()}
    # what was the paper's 'piecewise linear'? equally spaced tables of a few points (Fanuc's
    # native compensation has 4), holding the values of the best model fitted here
    base = models["lsq" if "lsq" in models else setting.methods[0]]
    coarse = {f"linear{n}": coarse_linear_model(base, n) for n in setting.linear_table_points}
    diag_coarse = validate_diagonal(columns, coarse) if coarse else {}
    figures = {
        "setting": {"seed": setting.seed, "x_source": setting.x_source,
                    "eps_um": {c: setting.eps_for(c) for c in fitting.COMPONENTS},
                    "diagonal_spacing_mm": setting.diagonal_spacing_mm, "methods": list(setting.methods)},
        "machine": {"machine_id": spec.machine_id, "travel_mm": {a: list(v) for a, v in spec.travel_mm.items()},
                    "paper_pv_um": dict(spec.straightness_pv_um)},
        "noise_um": {c: float(models[setting.methods[0]].components[c].noise_um) for c in fitting.COMPONENTS},
        "components": comp_rows,
        "validation": diag,
        "validation_linear_tables": {
            name: {d: {"after_um": diag_coarse[d]["methods"][name]["after_um"],
                       "table1": diag_coarse[d]["methods"][name]["table1"]} for d in diag_coarse}
            for name in coarse},
        "smoothness": smooth,
        "paper": {"components": {c: list(v) for c, v in PAPER_COMPONENTS.items()},
                  "validation": {d: list(v) for d, v in PAPER_VALIDATION.items()},
                  "table1": {f"{m}.{d}": list(v) for (m, d), v in PAPER_TABLE1.items()}},
    }
    figures["findings"] = findings(figures)
    return Reproduction(setting, spec, columns, models, figures)


def findings(fig: dict) -> list[dict]:
    """What reproduces and what does not: ``[{'claim', 'holds' (bool), 'detail', 'source'}]``,
    source 'paper' (a claim of the paper), 'this project' or 'hypothesis' (an explanation tried)."""
    v = fig["validation"]
    methods = list(next(iter(v.values()))["methods"])
    out = []

    def add(claim, holds, detail, source="paper"):
        out.append({"claim": claim, "holds": bool(holds), "detail": detail, "source": source})

    if "bspline" in methods:
        red = {d: v[d]["methods"]["bspline"]["reduction"] for d in "XYZ"}
        add("B-spline compensation cuts the diagonal error by over 90 % in X, Y and Z",
            all(r >= 0.9 for r in red.values()),
            ", ".join(f"{d} {v[d]['before_um']:.1f} -> {v[d]['methods']['bspline']['after_um']:.1f} um "
                      f"({100 * red[d]:.0f} %)" for d in "XYZ"))
    if {"bspline", "poly7"} <= set(methods):
        ok = all(v[d]["methods"]["bspline"]["table1"]["fluctuation_um"] < v[d]["methods"]["poly7"]["table1"]["fluctuation_um"]
                 and v[d]["methods"]["bspline"]["table1"]["mean_square_deviation_um2"]
                 < v[d]["methods"]["poly7"]["table1"]["mean_square_deviation_um2"] for d in "XYZ")
        add("B-spline beats the 7th-order polynomial (P-V and mean square deviation, every direction)", ok,
            ", ".join(f"{d} P-V {v[d]['methods']['bspline']['table1']['fluctuation_um']:.1f} vs "
                      f"{v[d]['methods']['poly7']['table1']['fluctuation_um']:.1f} um" for d in "XYZ"))
    if {"bspline", "linear"} <= set(methods):
        ok = all(v[d]["methods"]["bspline"]["table1"]["fluctuation_um"] < v[d]["methods"]["linear"]["table1"]["fluctuation_um"]
                 for d in "XYZ")
        add("B-spline beats piecewise-linear interpolation on the diagonal (static accuracy)", ok,
            ", ".join(f"{d} P-V {v[d]['methods']['bspline']['table1']['fluctuation_um']:.1f} vs "
                      f"{v[d]['methods']['linear']['table1']['fluctuation_um']:.1f} um" for d in "XYZ"))
        sm = fig["smoothness"]
        lag = sm["linear"]["max_servo_lag_um"]
        add("piecewise-linear correction has velocity jumps at its breakpoints, the B-spline is C2",
            sm["linear"]["max_slope_jump_um_per_m"] > 0 and sm["bspline"]["c2"],
            f"linear max slope jump {sm['linear']['max_slope_jump_um_per_m']:.1f} um/m "
            f"(velocity step {sm['linear']['max_velocity_step_um_per_s']:.2f} um/s at "
            f"{sm['linear']['feed_mm_per_min']:.0f} mm/min); bspline C2 {sm['bspline']['c2']}")
        add("those velocity jumps explain linear's worse Table 1 result (paper section 3: shock, servo lag)",
            lag >= 1.0,
            f"lag bound dv/Kv = {lag:.3f} um at Kv {sm['linear']['kv_per_s']:.0f}/s: far below the "
            f"paper's 15-20 um gap between linear and B-spline")
    if "lsq" in methods and "bspline" in methods:
        ok = all(v[d]["methods"]["lsq"]["after_um"] < v[d]["methods"]["bspline"]["after_um"] for d in "XYZ")
        add("penalised least squares (lsq) beats the paper's eps-tolerance B-spline", ok,
            ", ".join(f"{d} {v[d]['methods']['lsq']['after_um']:.1f} vs {v[d]['methods']['bspline']['after_um']:.1f} um"
                      for d in "XYZ"), source="this project")
    lt = fig["validation_linear_tables"]
    if lt:
        # the table size whose Z P-V is closest to the paper's linear result
        name = min(lt, key=lambda k: abs(lt[k]["Z"]["table1"]["fluctuation_um"] - PAPER_TABLE1[("linear", "Z")][0]))
        add("the paper's 'piecewise linear' result matches a coarse equally spaced linear table",
            all(abs(lt[name][d]["table1"]["fluctuation_um"] / PAPER_TABLE1[("linear", d)][0] - 1) <= 0.5 for d in "XYZ"),
            f"closest: {name[6:]} points per component, diagonal P-V "
            + ", ".join(f"{d} {lt[name][d]['table1']['fluctuation_um']:.1f} (paper {PAPER_TABLE1[('linear', d)][0]})"
                        for d in "XYZ")
            + "; all tables Z P-V: " + ", ".join(f"{k[6:]} pts {lt[k]['Z']['table1']['fluctuation_um']:.1f}" for k in lt),
            source="hypothesis")
    return out


# ---------------------------------------------------------------------------------- report
def format_report(fig: dict) -> str:
    """The aligned text report of :func:`run`'s figures (what ``python -m reproduction`` prints)."""
    L = []
    st, mach = fig["setting"], fig["machine"]
    methods = st["methods"]
    tr = mach["travel_mm"]
    L.append("Reproduction of Feng, Shen, Yao, Yang (2015), simulated machine (straightness only)")
    L.append(f"machine {mach['machine_id']}: travel X {tr['X'][1] - tr['X'][0]:.0f} x Y {tr['Y'][1] - tr['Y'][0]:.0f} "
             f"x Z {tr['Z'][1] - tr['Z'][0]:.0f} mm, seed {st['seed']}, noise (lsq estimate) "
             + ", ".join(f"{c} {v:.2f}" for c, v in fig["noise_um"].items()) + " um")
    L.append(f"X components from the {'machined guide surface (cutting, 13 000 mm)' if st['x_source'] == 'cutting' else 'no-load runs'}; "
             "Y, Z components from no-load laser runs; one bidirectional run per component")
    L.append("bspline tolerance eps (um): " + ", ".join(f"{c} {v:g}" for c, v in st["eps_um"].items())
             + "  (paper: 9 um for XZ; others in the paper's ratio eps/residual)")
    L.append("")
    L.append("Per component: uncompensated straightness and model residual at the measured targets (um)")
    hdr = f"{'comp':5s}{'measured':>9s}{'paper':>7s} |" + "".join(f"{m:>9s}" for m in methods) + f" |{'paper':>7s}"
    L.append(hdr)
    for row in fig["components"]:
        s = f"{row['component']:5s}{row['uncompensated_um']:9.1f}{row['paper_uncompensated_um']:7.0f} |"
        s += "".join(f"{row['methods'][m]['max_residual_um']:9.2f}" for m in methods)
        s += f" |{row['paper_residual_um']:7.1f}"
        if "bspline" in row["methods"]:
            s += f"   bspline: {row['methods']['bspline']['n_control_points']} control points"
        if "uncompensated_no_load_um" in row:
            s += f"; no-load run {row['uncompensated_no_load_um']:.1f} um"
        L.append(s)
    L.append("(residual = max |target average - model| with the set-up line removed; 'linear' interpolates the targets)")
    L.append("")
    v = fig["validation"]
    n = next(iter(v.values()))["n_points"]
    L.append(f"Validation: XY diagonal of the machined rectangle, {n} points at {st['diagonal_spacing_mm']:g} mm, "
             "straightness P-V against the LS line (um)")
    L.append(f"{'dir':4s}{'before':>8s}{'paper':>7s} |" + "".join(f"{m:>14s}" for m in methods) + f" |{'paper bspline':>14s}")
    for d in "XYZ":
        s = f"{d:4s}{v[d]['before_um']:8.1f}{v[d]['paper_before_um']:7.0f} |"
        s += "".join(f"{v[d]['methods'][m]['after_um']:7.1f} ({100 * v[d]['methods'][m]['reduction']:3.0f}%)" for m in methods)
        s += f" |{v[d]['paper_after_um']:7.1f} ({100 * (1 - v[d]['paper_after_um'] / v[d]['paper_before_um']):3.0f}%)"
        L.append(s)
    L.append("")
    L.append("Table 1: diagonal residual after compensation (measured - predicted, end-point line removed)")
    L.append(f"{'model':9s}{'dir':>4s} | {'P-V um':>7s}{'mean um':>8s}{'msd um2':>9s} | {'paper:':>7s}{'P-V':>6s}{'mean':>6s}{'msd':>7s}")
    for m in methods:
        for d in ("Z", "Y", "X"):
            t = v[d]["methods"][m]["table1"]
            s = f"{m:9s}{d:>4s} | {t['fluctuation_um']:7.1f}{t['mean_um']:8.1f}{t['mean_square_deviation_um2']:9.1f} |"
            if (m, d) in PAPER_TABLE1:
                p = PAPER_TABLE1[(m, d)]
                s += f"{'':7s}{p[0]:6.1f}{p[1]:6.1f}{p[2]:7.1f}"
            else:
                s += f"{'':7s}{'-':>6s}{'-':>6s}{'-':>7s}"
            L.append(s)
    L.append("")
    sm = fig["smoothness"]
    anym = next(iter(sm.values()))
    L.append(f"Smoothness of the correction at breakpoints (worst component; feed {anym['feed_mm_per_min']:.0f} mm/min, "
             f"servo Kv {anym['kv_per_s']:.0f}/s)")
    L.append(f"{'model':9s}{'slope jump um/m':>16s}{'curv. jump um/m2':>17s}{'vel. step um/s':>15s}{'lag um':>9s}{'C1':>4s}{'C2':>4s}")
    for m in methods:
        q = sm[m]
        L.append(f"{m:9s}{q['max_slope_jump_um_per_m']:16.3g}{q['max_curvature_jump_um_per_m2']:17.3g}"
                 f"{q['max_velocity_step_um_per_s']:15.3g}{q['max_servo_lag_um']:9.3g}"
                 f"{'yes' if q['c1'] else 'no':>4s}{'yes' if q['c2'] else 'no':>4s}")
    L.append("(lag = velocity step / Kv, the following-error bound of a first-order position loop)")
    lt = fig.get("validation_linear_tables", {})
    if lt:
        L.append("")
        L.append("Equally spaced linear tables through the lsq model (Fanuc native: 4 points), diagonal P-V um:")
        for k, t in lt.items():
            L.append(f"  {k[6:]:>3s} points: " + ", ".join(f"{d} {t[d]['table1']['fluctuation_um']:.1f}" for d in "XYZ"))
    L.append("")
    L.append("Findings (what reproduces and what does not):")
    for f in fig["findings"]:
        if f["source"] == "paper":
            tag = "reproduces" if f["holds"] else "DOES NOT reproduce"
        else:
            tag = f"{f['source']}: {'holds' if f['holds'] else 'does not hold'}"
        L.append(f"  [{tag}] {f['claim']}: {f['detail']}")
    L.append("  Why: the simulation is static and contains only the six straightness components plus white")
    L.append("  noise, so any model that follows the measured points (linear, lsq) is limited by noise alone;")
    L.append("  the X-direction diagonal sees only δx(y) (25 um here, paper 41 um, which must contain effects")
    L.append("  outside the straightness model), so a noise floor of ~4.5 sigma over 56 points caps its reduction.")
    return "\n".join(L)
