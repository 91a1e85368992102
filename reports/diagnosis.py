"""A diagnosis a calibration engineer can hand to a colleague: text and PNG plots.

- ``diagnosis.txt``: what was measured, the noise, each effect found with its parameters and
  uncertainty, the evidence, the error before and after (cross-validated), and what is left.
- ``residual_before.png`` / ``residual_after.png``: every run's residual of the straightness-only
  model and of the extended model, as the run measured it (set-up line, or constant for a path
  diagonal, removed), one panel per kind of run.
- ``effect_<n>_<name>.png``: the evidence for each effect: the residual of the extended model
  without that effect, on the runs that see it, next to the residual with it; a thermal change,
  a load and an Abbe error with the component's other runs beside them, each pass coloured by
  the state the effect depends on (:func:`effect_figure_state`). A periodic error
  has its own figure (:func:`periodic_evidence`): its search's periodogram, and the sinusoid in
  its component's straightness runs.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np

from fitting.holdout import measurement_residuals

#: Most panels in one residual figure (kinds of run beyond it are merged into the last panel).
MAX_PANELS = 12


def _kind_labels(columns: Mapping[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
    test = np.asarray(columns["test"]).astype(str)[rows]
    axis = np.asarray(columns["axis"]).astype(str)[rows]
    direction = np.asarray(columns["direction"]).astype(str)[rows]
    return np.where(test == "straightness", np.char.add(np.char.add("straightness ", axis), direction),
                    np.char.add(np.char.add(np.char.add("diagonal ", axis), " "), direction))


def _passes(res, travel: np.ndarray, mask: np.ndarray):
    """Row masks of each pass (run and travel direction) within ``mask``, points in order of s."""
    for g in np.unique(res.group[mask]):
        for t in ("forward", "reverse"):
            m = mask & (res.group == g) & (travel == t)
            if m.any():
                idx = np.flatnonzero(m)
                yield idx[np.argsort(res.s_mm[idx])], t


def _plot_residuals(path: Path, title: str, res, kinds: np.ndarray, travel: np.ndarray, noise_um,
                    marked: np.ndarray | None = None) -> None:
    """One panel per kind of run, each pass a line; ``marked`` (m,) bool rows drawn as red crosses
    (the reading errors the fits left out). ``noise_um``: float, or (m,) each row's instrument
    noise (:func:`_row_noise`; a panel's band is at its rows' median)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted(set(kinds.tolist()))[:MAX_PANELS]
    ncols = 3
    nrows = int(np.ceil(len(labels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 2.8 * nrows), squeeze=False, sharey=True)
    for ax, label in zip(axes.ravel(), labels):
        m = kinds == label
        for idx, t in _passes(res, travel, m):
            ax.plot(res.s_mm[idx], res.residual_um[idx], lw=0.7, marker=".", ms=2, ls="-" if t == "forward" else "--")
        if marked is not None and (marked & m).any():
            ax.plot(res.s_mm[marked & m], res.residual_um[marked & m], "x", color="red", ms=5)
        sig = float(np.median(np.broadcast_to(noise_um, m.shape)[m]))
        ax.axhspan(-2 * sig, 2 * sig, color="0.85", zorder=0)
        rms = float(np.sqrt(np.mean(res.residual_um[m] ** 2)))
        ax.set_title(f"{label}  (RMS {rms:.2f} um)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(labels):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("distance along run, mm", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("residual, um", fontsize=8)
    one = np.ndim(noise_um) == 0 or np.ptp(noise_um) == 0.0
    what = f"sigma = {float(np.max(noise_um)):.2f} um" if one else "sigma of each panel's instrument"
    fig.suptitle(f"{title}  (grey band: +-2 sigma noise, {what})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_effect(path: Path, title: str, without, with_, travel_without, travel_with,
                 colour: tuple | None = None) -> None:
    """The residual of the model refitted without the effect beside the residual with it, each
    pass a line (dashed: reverse). ``colour``: ``(values_without (m0,), values_with (m1,), label,
    names)``, the machine state the effect depends on at each row of either residual: each pass
    drawn in the colour of its mean value, on a colour bar, or, with ``names`` (value -> name),
    one colour per value with a legend (:func:`effect_figure_state`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True, layout="constrained")
    cmap = norm = None
    if colour is not None:
        both = np.concatenate([colour[0], colour[1]])
        both = both[np.isfinite(both)]
        if both.size:
            cmap = plt.get_cmap("tab10" if colour[3] else "coolwarm" if "°C" in colour[2] else "viridis")
            lo, hi = float(both.min()), float(both.max())
            norm = matplotlib.colors.Normalize(lo, hi if hi > lo else lo + 1.0)
    for k, (a, res, travel, name) in enumerate(((ax[0], without, travel_without, "without this effect"),
                                                (ax[1], with_, travel_with, "with it"))):
        shown = set()
        for idx, t in _passes(res, travel, np.ones(res.group.size, bool)):
            style = {"lw": 0.6, "marker": ".", "ms": 2, "ls": "-" if t == "forward" else "--"}
            if cmap is not None:
                v = colour[k][idx]
                v = float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else np.nan
                if colour[3]:
                    style["color"] = cmap(int(v)) if np.isfinite(v) else "0.75"
                    if k == 0 and v not in shown and np.isfinite(v):
                        style["label"] = colour[3][int(v)]
                        shown.add(v)
                else:
                    style["color"] = cmap(norm(v)) if np.isfinite(v) else "0.75"
            a.plot(res.s_mm[idx], res.residual_um[idx], **style)
        rms = float(np.sqrt(np.mean(res.residual_um**2)))
        a.set_title(f"{name}: RMS {rms:.2f} um", fontsize=9)
        a.set_xlabel("distance along run, mm", fontsize=8)
    ax[0].set_ylabel("residual, um", fontsize=8)
    if cmap is not None and colour[3]:
        ax[0].legend(fontsize=7, title=colour[2], title_fontsize=7)
    elif cmap is not None:
        bar = fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=list(ax))
        bar.set_label(colour[2], fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def effect_figure_state(effect: dict, columns: Mapping[str, np.ndarray],
                        rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, str, dict] | None:
    """What an effect's figure colours its passes by: the machine state the effect depends on.

    Parameters
    ----------
    effect : one entry of the report's ``effects``.
    columns : the machine's v1 columns (n,) each.
    rows : (n,) bool, the rows of the runs that see the effect.

    Returns
    -------
    ``(rows, values (n,), label, names)`` or None for an effect drawn without a state (a
    reversal's two passes are the line styles). ``rows`` adds the component's other straightness
    runs, for the contrast (a load's no-load runs); ``names`` maps categorical values to names
    ({} for a continuous state). Thermal: ``temperature_c``; load: the condition (0 no_load,
    1 cutting); Abbe: the offset axis' position on the straightness runs (NaN, drawn grey, on
    the diagonals, along which it changes).
    """
    n = len(np.asarray(columns["error_um"]))
    if effect["effect"] == "thermal" and "temperature_c" in columns:
        state = np.asarray(columns["temperature_c"], dtype=float), "temperature, °C", {}
    elif effect["effect"] == "load":
        cond = np.asarray(columns["condition"]).astype(str) if "condition" in columns else np.full(n, "no_load")
        state = (cond == "cutting").astype(float), "condition", {0: "no_load", 1: "cutting"}
    elif effect["effect"] == "abbe" and effect.get("offset_axis"):
        a = effect["offset_axis"]
        straight = np.asarray(columns["test"]).astype(str) == "straightness"
        state = np.where(straight, np.asarray(columns[f"{a.lower()}_mm"], dtype=float), np.nan), f"{a} position, mm", {}
    else:
        return None
    return (np.asarray(rows, dtype=bool) | _component_runs(columns, effect["component"]), *state)


def _component_runs(columns: Mapping[str, np.ndarray], component: str) -> np.ndarray:
    """(n,) bool: the straightness rows of ``component`` (PQ: axis P, direction Q)."""
    return ((np.asarray(columns["test"]).astype(str) == "straightness")
            & (np.asarray(columns["axis"]).astype(str) == component[0])
            & (np.asarray(columns["direction"]).astype(str) == component[1]))


class EffectEvidence(NamedTuple):
    """What the report draws for one accepted effect."""

    #: the extended model refitted without the effect (``Diagnosis.extended_model(without=...)``)
    model_without: object
    #: (n,) bool: the rows of the runs that see the effect (``FoundEffect.rows``, caller's order)
    rows: np.ndarray
    #: the effect's term as fitted in the extended model (``FoundEffect.term``); None: not drawn
    term: object = None
    #: ``Candidate.plot``: arrays of the effect's own search (periodic: its periodogram)
    plot: dict | None = None


def periodic_evidence(columns: Mapping[str, np.ndarray], model, term, rows: np.ndarray) -> dict:
    """A periodic error as its component's straightness runs show it: the partial residual,
    the residual of ``model`` (the extended model, with ``term``; each run's set-up line removed,
    :func:`fitting.holdout.measurement_residuals`) plus ``term``'s own contribution. Nothing is
    refitted.

    The figure of the other effects refits the model without the effect; for a periodic error
    that shows nothing, because a straightness spline refitted through the targets takes most of
    a sinusoid there (the trade the periodic test weighs, diagnosis.effects.periodic). The
    partial residual shows what the term carries, against the scatter of the data about it.

    Parameters
    ----------
    columns : the machine's v1 columns (n,) each.
    model : the extended model (``fitting.SpatialModel``).
    term : its ``diagnosis.terms.PeriodicTerm`` (component PQ, period, amplitude).
    rows : (n,) bool, the rows of the runs that see the effect; only the straightness runs of
        the term's component are used.

    Returns
    -------
    dict of arrays: ``position_mm`` (m,) the moving axis' position of each row, ``partial_um`` (m,)
    the partial residual, ``target_mm`` / ``target_mean_um`` (t,) its mean at each target,
    ``term_um`` (m,) the term at each row.
    """
    from fitting.component import cluster_positions
    from fitting.holdout import measurement_residuals

    comp = term.component
    sel = np.asarray(rows, dtype=bool) & _component_runs(columns, comp)
    res = measurement_residuals(columns, model.predict, sel)
    pos = np.stack([np.asarray(columns[c], dtype=float)[res.rows] for c in ("x_mm", "y_mm", "z_mm")], axis=1)
    own_um = term.predict(pos[:, 0], pos[:, 1], pos[:, 2])["XYZ".index(comp[1])]  # along Q, no state
    partial = res.residual_um + own_um
    p_mm = pos[:, "XYZ".index(comp[0])]
    run = np.asarray(columns["run_id"])[res.rows]
    index, targets = cluster_positions(p_mm, run=run)  # the targets as the fits group them
    means = np.bincount(index, weights=partial) / np.bincount(index)
    return {"position_mm": p_mm, "partial_um": partial, "target_mm": targets, "target_mean_um": means,
            "term_um": own_um}


def _plot_periodic(path: Path, title: str, effect: dict, evidence: dict, plot: dict | None) -> None:
    """The periodic error's figure: the search's periodogram (``plot``: ``Candidate.plot``) and
    the partial residual of its component's straightness runs (:func:`periodic_evidence`) with
    the fitted sinusoid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    par = effect["parameters"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [1, 1.6]})
    if plot is not None:
        period, gain, carried = (np.asarray(plot[k]) for k in ("period_mm", "delta_bic", "carried"))
        ax[0].plot(period, gain, color="0.6", lw=0.8, label="shape carries it (not a candidate)")
        ax[0].plot(period, np.where(carried, np.nan, gain), color="C0", lw=1.0, label="candidate periods")
        ax[0].axvline(par["period_mm"], color="C3", ls="--", lw=0.8, label=f"found: {par['period_mm']:.1f} mm")
        ax[0].axhline(0.0, color="0.3", lw=0.5)
        ax[0].legend(fontsize=7, loc="best")
    ev = effect.get("evidence") or {}
    if "delta_bic" in ev and "threshold_bic" in ev:
        ax[0].text(0.02, 0.03, f"joint test, all runs: BIC gain {ev['delta_bic']:.1f} (threshold {ev['threshold_bic']:.1f})",
                   transform=ax[0].transAxes, fontsize=7)
    ax[0].set_title(f"periodogram of {effect['component']}: BIC gain of a sinusoid over the shape alone", fontsize=8)
    ax[0].set_xlabel("period, mm", fontsize=8)
    ax[0].set_ylabel("BIC gain (straightness runs)", fontsize=8)
    p = evidence["position_mm"]
    ax[1].plot(p, evidence["partial_um"], ".", color="0.7", ms=2, label="readings")
    ax[1].plot(evidence["target_mm"], evidence["target_mean_um"], "o", color="k", ms=3, label="mean at each target")
    grid = np.linspace(p.min(), p.max(), 2000)
    w = 2.0 * np.pi * grid / par["period_mm"]
    a, b = par["amplitude_um"] * np.cos(par["phase_rad"]), par["amplitude_um"] * np.sin(par["phase_rad"])
    ax[1].plot(grid, a * np.sin(w) + b * np.cos(w), color="C3", lw=0.9, label="fitted sinusoid")
    scatter = float(np.sqrt(np.mean((evidence["partial_um"] - evidence["term_um"]) ** 2)))
    ax[1].set_title(f"{effect['component']} straightness runs: residual + the periodic term (nothing refitted); "
                    f"RMS about it {scatter:.2f} um", fontsize=8)
    ax[1].set_xlabel(f"{effect['component'][0]} position, mm", fontsize=8)
    ax[1].set_ylabel("um", fontsize=8)
    ax[1].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _place(effect: dict) -> str:
    if "plane" in effect:
        return f"plane {effect['plane']}"
    place = f"component {effect.get('component', '?')}"
    if "offset_axis" in effect:
        place += f", offset axis {effect['offset_axis']}"
    return place


def _fmt_params(effect: dict) -> str:
    unc = effect.get("uncertainty", {}) or {}
    parts = []
    for k, v in (effect.get("parameters") or {}).items():
        if isinstance(v, (int, float)):
            u = unc.get(k)
            parts.append(f"{k} = {v:.3g}" + (f" +- {u:.2g}" if isinstance(u, (int, float)) else ""))
    return ", ".join(parts)


def _fmt_angular(evidence: Mapping) -> str:
    """An Abbe term's tilt and level (the parts of its angular error only diagonals see), a
    positioning error's scale, a thermal change's slope (its plane's squareness per °C) or, on
    an axis' positioning, its expansion."""
    out = ""
    for key, label, unit in (("tilt_urad_per_m", "tilt", "urad/m"), ("level_urad", "level", "urad"),
                             ("scale_um_per_m", "scale", "um/m"), ("slope_urad_per_c", "slope", "urad/°C"),
                             ("expansion_um_per_m_per_c", "expansion", "um/m/°C")):
        v, sd = evidence.get(key), evidence.get(key + "_sd")
        if isinstance(v, (int, float)):
            out += f", {label} = {v:.3g}" + (f" +- {sd:.2g}" if isinstance(sd, (int, float)) else "") + f" {unit}"
    return out


def _headline(effect: dict) -> str:
    """``"abbe (component XZ, offset axis Y): urad = 14 +- 0.82, tilt = 6.01 +- 0.39 urad/m"``."""
    return f"{effect['effect']} ({_place(effect)}): {_fmt_params(effect)}{_fmt_angular(effect.get('evidence') or {})}"


#: Below this many standard deviations from zero (the parameters' joint z, evidence
#: ``z_score``) a not-identifiable effect's size says nothing: two-sided 95 %.
UNDETERMINED_Z = 2.0


def _undetermined(effect: dict) -> str:
    """What a not-identifiable effect's size is worth where its uncertainty covers zero: its
    value is then one resolution of a combination the runs do not determine (a 6.7 mm
    positioning error of Z +- 5.9 mm beside two Abbe errors the runs cannot test), however
    significant the term's presence (BIC 6061 there)."""
    z = (effect.get("evidence") or {}).get("z_score")
    if not isinstance(z, (int, float)) or z >= UNDETERMINED_Z:
        return ""
    return f"; the runs do not determine its size (the value is {z:.1f} sd from zero)"


#: Runs named where the effects make the overall held-out error larger (the JSON has them all).
WORSE_RUNS_SHOWN = 3


def _worse_lines(report: Mapping) -> list[str]:
    """Where the error with the effects exceeds the error without: the runs they make worse
    (``error_by_run``), beside what their own runs gain. A held-out run is predicted from the
    others only, so an effect found on some runs can change the prediction of one that does not
    show it."""
    before, after = report.get("error_before_um") or {}, report.get("error_after_um") or {}
    runs = report.get("error_by_run") or []
    if before.get("rms") is None or after.get("rms") is None or after["rms"] <= before["rms"] or not runs:
        return []

    def rms(sel, key):
        n = sum(r["n_points"] for r in sel)
        return (sum(r[key] ** 2 * r["n_points"] for r in sel) / n) ** 0.5 if n else None

    def growth(r):  # the run's share of the squared error the effects add, um^2 x points
        return (r["after_rms_um"] ** 2 - r["before_rms_um"] ** 2) * r["n_points"]

    total = sum(max(growth(r), 0.0) for r in runs)
    # the runs that carry a tenth of the added squared error or more
    worse = sorted((r for r in runs if growth(r) > 0.1 * total), key=growth, reverse=True)
    own = [r for r in runs if r["effects_seen"]]
    named = "; ".join(f"{r['run_id']} ({r['kind']}) {r['before_rms_um']:.2f} -> {r['after_rms_um']:.2f} um"
                      for r in worse[:WORSE_RUNS_SHOWN])
    more = f" and {len(worse) - WORSE_RUNS_SHOWN} more" if len(worse) > WORSE_RUNS_SHOWN else ""
    gain = (f"; on the runs the effects were found on, {rms(own, 'before_rms_um'):.2f} -> {rms(own, 'after_rms_um'):.2f} um"
            if own else "")
    return [f"   larger with the effects: held out, {named}{more} (RMS){gain}. A held-out run is predicted "
            "from the other runs only, and the effects change that prediction on runs that do not show them; "
            "check these runs before applying."]


def _fmt_err(e: Mapping) -> str:
    if e.get("rms") is None:
        return "not measurable out of sample (no held-out run can be predicted without the others)"
    return f"RMS {e['rms']:.2f} um, max {e['max']:.2f} um"


#: What separates aliased effects, per effect: the runs that see one and not the other.
_SEPARATE = {
    "squareness": "measure the face diagonals of each plane, or all four body diagonals (ISO 230-6)",
    "abbe": ("measure the component at two or more positions of each offset axis, changing one at a time "
             "(the other offsets and the temperature held)"),
    "thermal": "repeat runs at another temperature with the other conditions unchanged",
    "load": "measure cutting and no-load runs at the same temperature",
    "positioning": "measure the axis' positioning along itself (ISO 230-2), or the face diagonals of each plane",
}


#: Rejected candidates listed in the text report (the JSON has one per effect).
REJECTED_SHOWN = 3
#: Runs named per group whose residual exceeds its repeatability (the JSON lists them all).
UNEXPLAINED_RUNS_SHOWN = 6


def _key_name(key: str) -> str:
    """An effect key (``"positioning:ZZ"``, ``"abbe:XY:Z"``) as the report names the effect."""
    effect, *place = key.split(":")
    return f"{effect} {place[0]}" + (f" (offset {place[1]})" if len(place) > 1 else "")


def _short_place(d: dict) -> str:
    """``"XY"``, ``"XZ, offset Z"``: the place of an alias or rejected candidate."""
    where = str(d.get("plane") or d.get("component"))
    return where + (f", offset {d['offset_axis']}" if d.get("offset_axis") else "")


def _on_positioning(effect: dict) -> bool:
    """Whether ``effect`` sits on an axis' positioning component ``"PP"`` (lost motion, scale)."""
    comp = str(effect.get("component") or "")
    return len(comp) == 2 and comp[0] == comp[1]


def _alias_lines(effect: dict, aliases: list) -> list[str]:
    def at_one(a):  # what an untested place's runs are all at: one offset position, one temperature
        return f"{a['offset_axis']} position" if a.get("offset_axis") else "temperature"

    def untested(a):  # a place whose component's runs are all at one offset position or temperature,
        if a.get("testable") is not False:  # or a form between the targets they read
            return ""
        if a["effect"] == "straightness":
            return (f", its form between the {a['targets']} targets its runs read, which the diagonals see and "
                    "the runs do not")
        return f", which these runs cannot test: the {a['component']} runs are all at one {at_one(a)}"

    def measure(a):  # what would test an untested place
        if a["effect"] == "straightness":
            return f"; measure {a['component']} at more targets"
        return (f"; measure {a['component']} at two or more {at_one(a).replace('position', 'positions')}"
                .replace("more temperature", "more temperatures"))

    def together(a):  # swapped for several effects at once (core._aliases)
        return (" in place of " + ", ".join(_key_name(k) for k in a["in_place_of"]) + " together"
                if a.get("in_place_of") else "")

    def size(a):  # what the alias would be in the effect's place (core._alias_parameters)
        if not a.get("parameters"):
            return ""
        name, v = next(iter(a["parameters"].items()))
        return f", {name} = {v:.3g}"

    alt = "; ".join(f"{a['effect']} {_short_place(a)}{together(a)}"
                    + f" (BIC {a['delta_bic']:+.1f} if swapped, correlation {a['correlation']:.2f}"
                    + f"{size(a)}{untested(a)})"
                    for a in aliases)
    hint = _SEPARATE.get("positioning" if _on_positioning(effect) else effect["effect"],
                         "measure runs that see one and not the other")
    if effect["effect"] == "thermal" and _on_positioning(effect):
        hint += ", at two or more temperatures"
    hint += "".join(dict.fromkeys(measure(a) for a in aliases if a.get("testable") is False))
    return [f"   NOT IDENTIFIABLE: these runs explain the data as well{' or better' if min(a['delta_bic'] for a in aliases) < 0 else ''} "
            f"with {alt}. The value is one resolution of their combination, not a finding about this place; it is "
            f"not applied to the model. To separate them, {hint}."]


def _coverage_lines(method: Mapping) -> list[str]:
    """What the runs could test (``method.tested`` / ``method.not_testable``): an effect that was
    not found is only absent where it was tested."""
    tested, missing = method.get("tested") or {}, method.get("not_testable") or {}
    if not tested and not missing:
        return []
    out = ["", "What these runs could test:"]
    for effect, places in tested.items():
        where = []
        for p in places:
            w = _short_place(p)
            if p.get("period_range_mm"):
                lo, hi = p["period_range_mm"]
                w += f" ({lo:.0f}-{hi:.0f} mm)"
            where.append(w)
        out.append(f"  {effect}: " + "; ".join(where))
    for effect, needs in missing.items():
        out.append(f"  {effect}: not testable here; it needs {needs}")
    return out


def report_text(report: dict) -> str:
    """The diagnosis report (contracts §3 JSON) as text."""
    lines = [
        f"Truerail diagnosis: machine {report['machine_id']}, model version {report['model_version']}",
        "",
    ]
    method = report.get("method", {})
    if method:
        lines.append(
            f"Data: {method.get('n_points', '?')} points in {method.get('n_runs', '?')} runs; straightness-only "
            f"model by '{method.get('base_method', '?')}'; errors by {method.get('cv_folds_over_runs', '?')}-fold "
            "cross-validation over runs (never on the fitted points)."
        )
        alone = method.get("runs_alone_on_their_component") or []
        if alone:
            lines.append(
                "Runs that are the only run of their component, so that no other run can predict them, left out "
                "of the errors: " + ", ".join(alone) + ". Measure each component in a second set-up (at other "
                "positions of the other axes) to validate its shape out of sample."
            )
        others = [r for r in method.get("runs_not_cross_validated") or [] if r not in set(alone)]
        if others:
            lines.append(
                "Runs that no fold can predict without them (the others do not determine the model), left out "
                "of the errors: " + ", ".join(others) + ". Measure the full diagonal "
                "set (ISO 230-6: four body diagonals) to validate the effects they carry."
            )
    groups = report.get("noise_by_instrument") or []
    unrepeated = bool(groups) and all(g.get("repeatability_um") is None for g in groups)
    if "noise_um" in report and unrepeated:
        lines.append(
            f"Residual scatter: {report['noise_um']:.2f} um. No run read a target twice, so the measurement noise "
            "is not measured apart from the form the targets cannot resolve: this is an upper bound of the noise. "
            "Measure the runs forward and back (ISO 230-2: five bidirectional cycles) to separate them."
        )
    elif "noise_um" in report:
        lines.append(f"Measurement noise (estimated from the data): {report['noise_um']:.2f} um")
    lines += _instrument_lines(report.get("noise_by_instrument"))
    drift = report.get("measurement_drift")
    if drift:
        r = drift["rate_um_per_h"]
        gain = f"BIC gain {drift['delta_bic']:.0f}"
        if "delta_bic_correlated_noise" in drift:
            gain += (f", {drift['delta_bic_correlated_noise']:.0f} with the readings' correlation in time allowed for "
                     f"(a reading worth {drift['information_share']:.2f} of an independent one on average)")
        lines.append(
            f"The runs drifted in time while they were measured: a rate per run (median {r['median']:+.2f} um/h, "
            f"largest {r['max']:.2f} um/h over {drift['n_runs']} runs; {gain}) is part "
            "of every run's set-up, like its reference line, and the effects below are found with it removed "
            "(left in, a drift of one sign looks like a reversal). Check the laser's environmental compensation "
            "and the machine's warm-up (ISO 230-3) before the next campaign."
        )
        lines += _drift_caveat(drift.get("by_kind", {}))
    lines += _outlier_lines(report.get("outliers"))
    beyond = report.get("beyond_straightness")
    if beyond:
        comps = "; ".join(f"{c} measured over {v['lo_mm']:.0f}-{v['hi_mm']:.0f} mm" for c, v in beyond["components"].items())
        lines.append(
            f"Diagonal points beyond the straightness runs' travel, left out: {beyond['n_points']} of "
            f"{beyond['n_points_diagonal']} in {len(beyond['runs'])} runs ({comps}). The shapes are not measured there; "
            "measure the straightness runs over the diagonals' whole travel to use them."
        )
    unmeasured = report.get("unmeasured_components")
    if unmeasured:
        comps, runs = ", ".join(unmeasured["components"]), len(unmeasured["run_ids"])
        segs = "; ".join(f"{c}: {n} segments" for c, n in (unmeasured.get("standin_segments") or {}).items())
        standin = (f"a free shape of each along those runs ({segs}; not in the compensation)" if segs else
                   "no free shape of it, since the runs' positions allow none")
        if unmeasured["left_out"]:
            tail = (f"them. The model held {standin}, and still left structure on those runs "
                    f"({', '.join(unmeasured['structure_on'])}): the unmeasured shape would be taken for other "
                    f"effects, so they are left out. Measure the straightness of {comps} to use them.")
        else:
            tail = (f"them. The model holds {standin}, so an effect the diagonals see gains only what that shape "
                    "cannot stand in for (a squareness, a line along each diagonal, keeps its gain), and it leaves "
                    "no structure on those runs, so they are used.")
        lines.append(f"No straightness run measured {comps}; {unmeasured['n_points']} diagonal points in {runs} "
                     "runs see " + tail)
    no_t = report.get("runs_without_temperature")
    if no_t:
        runs = ", ".join(no_t["run_ids"])
        lines.append(
            f"Runs without a temperature reading ({runs}; {no_t['n_points']} points), on a machine whose other runs "
            + (f"have one: a thermal change was found ({', '.join(no_t['thermal_components'])}) without them, which "
               "their unknown temperature would contradict, so they are left out of this diagnosis. Record "
               "temperature_c on every run." if no_t["left_out"] else
               "have one: no thermal change was found without them, so they are used, taken at the reference "
               "20 °C.")
        )
    lines += [
        f"Error of the straightness-only model: {_fmt_err(report['error_before_um'])}",
        f"Error with the effects found:        {_fmt_err(report['error_after_um'])}",
        *_worse_lines(report),
        "",
    ]
    if report.get("effects_in_current_model"):
        lines.append("The current model already includes: " + ", ".join(report["effects_in_current_model"])
                     + " (the diagnosis starts from the straightness-only model, so they are found again).")
        lines.append("")
    effects = report.get("effects", [])
    if not effects:
        lines.append("No effect beyond the straightness-only model is significant against the noise.")
    # the findings first; the effects the runs cannot tell from another explanation after them
    held = [not (e.get("evidence") or {}).get("identifiable", True) for e in effects]
    shown = [e for e, h in zip(effects, held) if not h] + [e for e, h in zip(effects, held) if h]
    n_found = len(effects) - sum(held)
    for i, e in enumerate(shown, 1):
        if i == n_found + 1:
            lines.append("Not identifiable (reported, not applied to the model):")
        lines.append(f"{i}. {_headline(e)}{_undetermined(e) if i > n_found else ''}")
        lines.append(f"   error before {_fmt_err(e['error_before_um'])} -> after {_fmt_err(e['error_after_um'])}")
        if e["effect"] == "reversal" and _on_positioning(e):
            a = e["component"][0]
            lines.append(f"   lost motion of the {a} drive (backlash; ISO 230-2's reversal value B), seen along the "
                         f"diagonals: the control's backlash compensation of {a} takes it, not a cross-error table.")
        slope = (e.get("evidence") or {}).get("slope_urad_per_c")
        if e["effect"] == "thermal" and isinstance(slope, (int, float)):
            comp = e["component"]
            plane = next(p for p in ("XY", "YZ", "ZX") if set(p) == set(comp))
            lines.append(f"   its slope is the squareness of plane {plane} changing by {slope:+.3g} urad per °C (a column "
                         "or cross-rail tilting as the structure warms), seen by the diagonals at their different "
                         f"temperatures; on component {comp[::-1]} it would be the same term.")
        expansion = (e.get("evidence") or {}).get("expansion_um_per_m_per_c")
        if e["effect"] == "thermal" and isinstance(expansion, (int, float)):
            a = e["component"][0]
            lines.append(f"   the {a} axis' positioning changes with temperature: it expands by {expansion:+.3g} um/m per °C "
                         "against the parts (the scale's or the screw's expansion left uncompensated; ISO 230-3), "
                         "seen by the diagonals at their different temperatures.")
        shared = (e.get("evidence") or {}).get("scale_seen_only_with") or []
        if shared and "scale_um_per_m" in (e.get("evidence") or {}):
            lines.append(f"   its scale is seen only in one sum with the scales of {', '.join(shared)} (along body "
                         "diagonals every axis' scale gives the same slope): it stands for that sum. "
                         "To split it, measure each axis along itself (ISO 230-2) or the face diagonals.")
        if (e.get("evidence") or {}).get("level_is_also") and "level_urad" in e["evidence"]:
            q = e["component"][1]
            lines.append(f"   its level is also a scale of {q} (positioning {q}{q}: the same term, {q} error in "
                         f"proportion to {q}); the runs cannot tell them apart, and a scale error of {q} is in "
                         f"its level and size. Measure {q} along itself (ISO 230-2) to split them.")
        aliases = (e.get("evidence") or {}).get("aliases") or []
        if aliases:
            lines += _alias_lines(e, aliases)
        left = (e.get("evidence") or {}).get("unexplained_on_its_runs") or []
        if left:
            lines.append(f"   caution: its runs still carry structure that no effect explains ({', '.join(left)}); "
                         "part of this effect may stand in for an effect outside the known set.")
        evidence = {k: v for k, v in (e.get("evidence") or {}).items() if isinstance(v, (int, float, str))}
        if evidence:
            lines.append("   evidence: " + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                                                   for k, v in list(evidence.items())[:8]))
    rejected = report.get("strongest_rejected") or []
    if rejected:
        lines.append("")
        lines.append("Closest to acceptance, not accepted (BIC gain against the step's threshold):")
        for r in rejected[:REJECTED_SHOWN]:
            line = (f"  - {r['effect']} ({_short_place(r)}{', ' + r['variant'] if r.get('variant') else ''}): "
                    f"{r['delta_bic']:+.1f} (needs > {r['threshold_bic']:.1f})")
            if r.get("marginal_delta_bic") is not None:  # null in JSON when not finite
                line += f", marginal likelihood {r['marginal_delta_bic']:+.1f} (needs > 0)"
                if r["effect"] == "periodic" and r["delta_bic"] > r["threshold_bic"] and r["marginal_delta_bic"] <= 0:
                    line += ("\n    the straightness shape explains these readings as well as the sinusoid:"
                             "\n    the runs cannot tell a periodic error from the form at this period."
                             f"\n    Compare it with the pitch of {r['component'][0]}'s drive elements "
                             "(screw lead, rack, pinion, scale).")
            if r.get("delta_bic_small_sample") is not None:
                line += (f", F form {r['delta_bic_small_sample']:+.1f} (noise variance on the residual's degrees "
                         "of freedom; needs the same)")
            if r.get("delta_bic_correlated_noise") is not None:
                line += (f", {r['delta_bic_correlated_noise']:+.1f} with its readings' correlation in time allowed "
                         f"for (each worth {r['information_share']:.2f} of an independent one; needs the same)")
            lines.append(line)
    lines += _coverage_lines(method)
    unexplained = report.get("unexplained") or []
    lines.append("")
    if unexplained:
        lines.append("Structure left that no known effect explains (residual not like independent noise):")
        in_time = [u for u in unexplained if u.get("test") == "signs" and (u.get("passes") or {}).get("pattern") == "in_time"]
        marked = [u for u in unexplained if u.get("test") == "repeatability" and u.get("noise_correlated_in_time")]
        if len(in_time) < 2:  # one kind: its entries in full
            in_time, marked = [], []
        for u in unexplained:
            if not any(u is v for v in in_time + marked):
                lines.append("  - " + _unexplained_line(u))
        lines += _in_time_lines(in_time, marked)
    elif unrepeated:
        lines.append("What is left shows no structure to the runs tests of the signs along each pass (Bonferroni-"
                     "corrected at 1 %); with no target read twice it could not be tested against a repeatability.")
    else:
        lines.append("What is left looks like measurement noise (runs tests of the signs along each pass, and each "
                     "instrument group's residual against its own repeatability; Bonferroni-corrected at 1 %).")
    return "\n".join(lines) + "\n"


def _unexplained_line(u: dict) -> str:
    """One entry of the report's ``unexplained`` list, in words."""
    if u.get("test") == "signs":
        return _signs_line(u)
    if u.get("test") != "repeatability":
        return ", ".join(f"{k} = {v}" for k, v in u.items())
    runs = u.get("run_ids") or []
    shown = ", ".join(runs[:UNEXPLAINED_RUNS_SHOWN]) + (f" and {len(runs) - UNEXPLAINED_RUNS_SHOWN} more"
                                                       if len(runs) > UNEXPLAINED_RUNS_SHOWN else "")
    where = f"; largest on {shown}" if runs else ""
    inst = f", {u['instrument']}" if u.get("instrument") else ""
    return (f"{u['runs']} ({u['condition']}{inst}): residual {u['residual_sd_um']:.2f} um per reading against a "
            f"repeatability of {u['repeatability_um']:.2f} um ({u['rms_over_repeatability']:.1f}x, "
            f"p = {u['p_value']:.1g}){where}. "
            + ("These runs' readings are correlated in time (above): neighbouring readings of a pass are alike, so "
               "the repeatability, taken from them, is too small, and the ratio is no evidence of a shape."
               if u.get("noise_correlated_in_time") else
               "The runs differ from one another, or from the model, by more than their own passes do: a shape "
               "seen in some runs only, or one that changes with a fixed axis or the time in a way no known effect "
               "follows."))


def _widening(rho: float) -> float:
    """How much wider an uncertainty of a slowly varying term is under AR(1) noise of lag-1
    ``rho`` than for independent readings: sqrt((1 + rho) / (1 - rho))."""
    return float(np.sqrt((1 + rho) / (1 - rho))) if rho < 1 else float("inf")


def _in_time_lines(signs: list[dict], marked: list[dict]) -> list[str]:
    """The ``unexplained`` entries of several kinds of run whose noise is correlated in time, as
    one paragraph instead of one each: the signs entries whose passes are ``in_time``, ``signs``,
    and the groups' lack-of-fit entries on such runs, ``marked``. None without ``signs``."""
    if not signs:
        return []
    widen = _widening(max(u["passes"]["difference_lag1_autocorrelation"] for u in signs))
    shares = [u["passes"].get("information_share", 1.0) for u in signs]
    out = [f"  - Noise correlated in time along each pass, on {len(signs)} kinds of run (air turbulence in the beam "
           "path, vibration, a drift within a pass), not a shape the machine repeats: the difference of a run's "
           "passes at a target, where the machine's error cancels, is correlated from one reading to the next, and "
           "the residual is in the passes' sum and difference alike."]
    for u, share in zip(signs, shares):
        ps = u["passes"]
        worth = f"; each reading worth {share:.2f} of an independent one" if share < 1.0 else ""
        out.append(f"      {u['runs']}: runs test z = {u['runs_test_z']:.1f}, lag-1 autocorrelation "
                   f"{ps['difference_lag1_autocorrelation']:.2f} of the difference "
                   f"(z = {ps['difference_lag1_z']:.1f}); sum {ps['sum_over_noise']:.1f}x, "
                   f"difference {ps['difference_over_noise']:.1f}x the noise; RMS {u['rms_um']:.2f} um{worth}")
    if max(shares) < 1.0:
        out.append("    The effects' tests and uncertainties allowed for it, which widens an uncertainty these readings "
                   f"determine by up to {widen:.1f}x.")
    elif min(shares) < 1.0:
        out.append("    The effects' tests and uncertainties allowed for it where a reading's worth is given; the others' "
                   f"readings count as independent, optimistic by up to about {widen:.1f}x.")
    else:
        out.append("    The tests and uncertainties in this report treat readings as independent: for these runs they "
                   f"are optimistic by up to about {widen:.1f}x.")
    if marked:
        groups = ", ".join(f"{u['runs']} ({u['condition']}) {u['rms_over_repeatability']:.1f}x" for u in marked)
        out.append(f"    Residual against repeatability: {groups}. No evidence of a shape: the repeatability is "
                   "taken from neighbouring readings of a pass, which such noise makes alike, so it is too small.")
    return out


def _signs_line(u: dict) -> str:
    """A ``"signs"`` entry of ``unexplained`` in words, with what its runs' two passes say of it
    (``passes``, diagnosis.core._pass_pattern)."""
    signs = ("the residual's signs along the passes change less often than noise's do"
             if u.get("signs_significant", True) else "the residual's signs along the passes alone do not show it")
    line = (f"{u['runs']}: {signs} (runs test z = {u['runs_test_z']:.1f}, p = {u['p_value']:.1g}; lag-1 "
            f"autocorrelation {u['lag1_autocorrelation']:.2f}), RMS {u['rms_um']:.2f} um ({u['rms_over_noise']:.1f}x "
            "the noise).")
    ps = u.get("passes")
    if not ps:
        return line + (" Too few of its targets are read in both a forward and a reverse pass of one run (passes "
                       "of equal length) for the passes to tell what it is.")
    sums = f"the passes' sum is {ps['sum_over_noise']:.1f}x the noise, their difference {ps['difference_over_noise']:.1f}x"
    rho = ps["difference_lag1_autocorrelation"]
    if ps["pattern"] == "both_passes":
        return line + (f" Both passes of a run carry it ({sums}): a shape along the travel that the machine "
                       "repeats and the model lacks.")
    if ps["pattern"] == "between_passes":
        return line + (f" It is in the difference between the passes ({sums}): the forward and reverse passes "
                       "differ by a shape along the travel, a reversal that is not constant (lost motion or "
                       "hysteresis that changes with position).")
    if ps["pattern"] == "in_time":
        optimism = _widening(rho)
        share = ps.get("information_share", 1.0)
        tests = (f" The effects' tests and uncertainties allowed for it: each of these readings counts as "
                 f"{share:.2f} of an independent one, which widens an uncertainty they determine by up to "
                 f"{optimism:.1f}x." if share < 1.0 else
                 " The tests and uncertainties in this report treat readings as independent: for these runs they "
                 f"are optimistic by up to about {optimism:.1f}x.")
        return line + (f" It is in the passes' sum and difference alike ({sums}; lag-1 autocorrelation {rho:.2f} "
                       f"of the difference, z = {ps['difference_lag1_z']:.1f}): noise correlated in time along "
                       "each pass (air turbulence in the beam path, vibration, a drift within a pass), not a shape "
                       f"the machine repeats.{tests}")
    return line + f" Its two passes do not tell whether the machine repeats it ({sums})."


def write_report(out_dir: str | Path, report: dict, columns: Mapping[str, np.ndarray], base_model, extended_model,
                 evidence: list | None = None) -> list[Path]:
    """Write the text report and plots into ``out_dir``; return the files written.

    Parameters
    ----------
    report : the diagnosis JSON (contracts §3).
    columns : the machine's v1 columns (as given to the diagnosis).
    base_model, extended_model : ``SpatialModel`` before and after the effects.
    evidence : for each reported effect, an :class:`EffectEvidence` (or its first two fields,
        ``(model_without_it, rows)``); None to skip the effects' figures.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    text = out / "diagnosis.txt"
    text.write_text(report_text(report))
    written.append(text)
    (out / "diagnosis.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    written.append(out / "diagnosis.json")
    before = measurement_residuals(columns, base_model.predict)
    after = measurement_residuals(columns, extended_model.predict)
    kinds = _kind_labels(columns, before.rows)
    travel = np.asarray(columns["travel"]).astype(str)
    for name, res, title in (("residual_before.png", before, "straightness-only model"),
                             ("residual_after.png", after, "model with the effects found")):
        marked, what = left_out_rows(report, columns, res.rows)
        _plot_residuals(out / name, f"{report['machine_id']}: residual of the {title} (dashed: reverse passes"
                        + (f", x: {what} left out)" if what else ")"),
                        res, kinds, travel[res.rows], _row_noise(report, columns, res.rows), marked)
        written.append(out / name)
    for i, (effect, ev) in enumerate(zip(report.get("effects", []), evidence or []), 1):
        ev = EffectEvidence(*ev)
        path = out / f"effect_{i}_{effect['effect']}.png"
        if effect["effect"] == "periodic" and ev.term is not None:
            _plot_periodic(path, _headline(effect), effect,
                           periodic_evidence(columns, extended_model, ev.term, ev.rows), ev.plot)
        else:
            state = effect_figure_state(effect, columns, ev.rows)
            rows = ev.rows if state is None else state[0]
            w = measurement_residuals(columns, ev.model_without.predict, rows)
            a = measurement_residuals(columns, extended_model.predict, rows)
            colour = None if state is None else (state[1][w.rows], state[1][a.rows], state[2], state[3])
            _plot_effect(path, _headline(effect), w, a, travel[w.rows], travel[a.rows], colour)
        written.append(path)
    return written


def left_out_rows(report: dict, columns: Mapping[str, np.ndarray], rows: np.ndarray) -> tuple[np.ndarray, str]:
    """Which of ``rows`` (m,) (indices into ``columns``) the diagnosis left out, and what they are
    ("" if none): its reading errors (``outliers.points``) and the runs without a temperature
    reading it left out (``runs_without_temperature``). A plot of every row marks them, so that a
    run drawn far off the model is not read as the model's error."""
    errors = np.isin(rows, [p["row"] for p in (report.get("outliers") or {}).get("points") or []])
    no_t = report.get("runs_without_temperature") or {}
    unread = np.zeros(rows.size, dtype=bool)
    if no_t.get("left_out"):
        unread = np.isin(np.asarray(columns["run_id"]).astype(str)[rows], no_t["run_ids"])
    what = [w for w, m in (("reading errors", errors), ("runs without temperature", unread)) if m.any()]
    return errors | unread, " and ".join(what)


def _row_noise(report: dict, columns, rows: np.ndarray):
    """The noise of each of ``rows`` (m,) (indices into ``columns``): its group's in the final
    model (``noise_by_instrument``: by run kind, condition and instrument, diagnosis.noise), or the
    report's one ``noise_um`` when no group is weighted."""
    noise = float(report.get("noise_um", 1.0))
    groups = report.get("noise_by_instrument") or []
    if all(g["weight"] == 1.0 for g in groups):
        return noise
    from diagnosis.data import run_kind
    from diagnosis.noise import group_key, instrument_labels

    inst = instrument_labels(np.asarray(columns["instrument"], dtype=object)[rows]) if "instrument" in columns \
        else np.full(rows.size, "")
    cutting = np.asarray(columns["condition"]).astype(str)[rows] == "cutting" if "condition" in columns \
        else np.zeros(rows.size, dtype=bool)
    keys = group_key(run_kind(*(np.asarray(columns[c])[rows] for c in ("test", "axis", "direction"))), cutting, inst)
    out = np.full(rows.size, noise)
    for g in groups:
        out[keys == group_key([g["runs_kind"]], [g["condition"] == "cutting"], [g["instrument"] or ""])[0]] = g["noise_um"]
    return out


def _group_name(g: dict) -> str:
    what = [w for w in ("cutting" if g.get("condition") == "cutting" else None, g.get("instrument")) if w]
    return g["runs_kind"] + (f" ({', '.join(what)})" if what else "")


def _instrument_lines(groups) -> list[str]:
    """The noise of each instrument group, when their rows are weighted (diagnosis.noise)."""
    if not groups or all(g["weight"] == 1.0 for g in groups):
        return []
    parts = []
    for g in groups:
        rep, res = g.get("repeatability_um"), g.get("residual_noise_um")
        rep_s = (f"repeatability {rep:.2f} um" if rep is not None
                 else f"no repeated target, noise {res:.2f} um from the model's residual" if res is not None
                 else "no repeated target")
        rms = g.get("rms_residual_um")
        parts.append(f"{_group_name(g)}: {rep_s}, {g['runs']} runs, weight {g['weight']:.2f}, "
                     f"noise in the final model {g['noise_um']:.2f} um"
                     + (f", RMS residual {rms:.2f} um" if rms is not None else ""))
    return ["The instruments differ in noise, so each row is weighted by 1 / its instrument's noise "
            "variance (the repeatability of its runs' passes at the same target; for runs measured once "
            "there, their residual once the effects are found):"] + [f"  - {p}" for p in parts]


#: A drift in time comes from the laser's environment or the machine's warm-up, shared by runs
#: measured near one time; one kind of run drifting this many times faster than the median kind
#: points at something of that kind instead.
DRIFT_CONCENTRATION = 3.0


def _drift_caveat(by_kind: dict) -> list[str]:
    """A paragraph when the drift is mostly in one kind of run measured forward then back once:
    there a drift in time and a reversal that changes linearly along the travel make the passes
    differ alike (by a line in position), and only more cycles tell them apart."""
    if len(by_kind) < 2:
        return []
    top = max(by_kind, key=lambda k: by_kind[k]["rms"])
    median = float(np.median([v["rms"] for v in by_kind.values()]))
    if not by_kind[top]["one_cycle"] or by_kind[top]["rms"] <= DRIFT_CONCENTRATION * median:
        return []
    return [f"The drift is mostly in the {top} runs (RMS {by_kind[top]['rms']:.2f} um/h over "
            f"{by_kind[top]['n_runs']} runs; median {median:.2f} um/h over the {len(by_kind)} kinds of run), "
            "each measured forward then back once. There a drift in time and a reversal that changes along "
            "the travel (a backlash growing with position) make the two passes differ alike, and the reversal "
            "reported is then the one at the turning point. Two or more bidirectional cycles per run "
            "(ISO 230-2) tell them apart."]


def _outlier_lines(outliers: dict | None, shown: int = 10) -> list[str]:
    """Text lines for the report's ``outliers`` (isolated reading errors left out)."""
    if not outliers:
        return []
    lines = []
    pts = outliers.get("points") or []
    if pts:
        n_nb = sum(p.get("test") == "neighbours" for p in pts)
        lines.append(f"Reading errors left out: {len(pts)} point(s) (a beam cut or a knocked optic). Re-measure the "
                     "target if it matters.")
        if n_nb < len(pts):
            lines.append(
                f"  {len(pts) - n_nb} disagree with their run's other passes at the same target by more than "
                f"{outliers['threshold_z']:.1f} sd (the bound is Bonferroni's over the {outliers['n_points_tested']} "
                f"points tested, at {outliers['alpha']:g}). With two passes both readings of the target are left "
                "out, since either may be the wrong one.")
        one = outliers.get("one_pass")
        if n_nb and one:
            lines.append(
                f"  {n_nb} in runs measured once at their targets are off the line through their neighbours in the "
                f"residual of the straightness shapes by more than {one['threshold_z']:.1f} sd (over the "
                f"{one['n_points_tested']} points of {one['n_runs_tested']} such runs), and no other run of their "
                "component is off the same way there.")
        for p in pts[:shown]:
            where = ", ".join(f"{c[0]} {p[c]:.1f}" for c in ("x_mm", "y_mm", "z_mm"))
            when = f" at {p['measured_at']}" if p.get("measured_at") else ""
            against = "its neighbours along the pass" if p.get("test") == "neighbours" else "its other passes"
            lines.append(f"  run {p['run_id']} {p['travel']}{when} ({where} mm): {p['error_um']:.2f} um, "
                         f"{p['deviation_um']:+.2f} um from {against} ({abs(p['z']):.1f} sd)")
        if len(pts) > shown:
            lines.append(f"  ... and {len(pts) - shown} more (JSON report, outliers.points)")
    if outliers.get("not_isolated_runs"):
        lines.append("Runs whose passes disagree at many targets, not at isolated readings (kept; check the set-up): "
                     + ", ".join(outliers["not_isolated_runs"]))
    return lines
