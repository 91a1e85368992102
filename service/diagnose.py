"""``truerail diagnose``: the closed loop on one machine's stored runs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fitting.component import jsonable
from service.modeling import machine_columns


@dataclass
class DiagnoseOutcome:
    report: dict
    applied_version: int | None
    files: list


def _place_key(effect: dict) -> tuple[str, ...]:
    """An effect's name and place, e.g. ``("abbe", "XY", "Z")``."""
    return tuple(str(effect[k]) for k in ("effect", "plane", "component", "offset_axis") if effect.get(k))


def diagnose_machine(wh, machine_id: str, *, apply: bool = False, report_dir: str | None = None) -> DiagnoseOutcome:
    """Diagnose ``machine_id`` against its current (latest) model.

    The residual of the current model's method on every run is tested for the effects of
    contracts §2; ``apply`` registers the model with the effects found as a new version (its
    parent is the diagnosed version); ``report_dir`` writes the text + PNG report there.
    """
    from diagnosis import diagnose

    record = wh.load_model(machine_id)
    base_method = record["method"].split("+")[0]
    columns, _ = machine_columns(wh, machine_id)  # the latest campaign per kind of run, as the fit uses
    result = diagnose(columns, base_method=base_method)
    report = jsonable(result.to_report(machine_id, int(record["version"])))
    # The diagnosis starts from the straightness-only model, so effects a previous --apply added
    # are found again: say so, and do not register the same extension twice.
    in_model = {_place_key(e) for e in record.get("effects") or []}
    report["effects_in_current_model"] = sorted(" ".join(k) for k in in_model)
    applied = None
    # An effect the runs cannot tell from another (evidence "aliases") is one resolution of their
    # combination: compensating it would correct the measured runs and add its error everywhere
    # else in the volume. It is reported, never applied.
    held_back = result.not_identifiable()
    applicable, report["not_applied"] = [], []
    for e in report["effects"]:
        if e["evidence"].get("identifiable", True):
            applicable.append(e)
            continue
        report["not_applied"].append(
            {"effect": e["effect"], **{k: e[k] for k in ("plane", "component", "offset_axis") if k in e},
             "reason": "not identifiable: the runs cannot tell it from "
                       + ", ".join(" ".join(_place_key(a)) for a in e["evidence"]["aliases"])})
    found = {_place_key(e) for e in applicable}
    if apply and applicable and not (found <= in_model and record["method"].endswith("+effects")):
        extended = result.extended_model(without=held_back)
        after = result.error_after_without(held_back) if held_back else report["error_after_um"]
        effects = [{k: v for k, v in e.items() if k in ("effect", "plane", "component", "offset_axis", "parameters")}
                   for e in applicable]
        stats_t = {}
        temperature = np.asarray(columns.get("temperature_c", []), dtype=float)
        if any(e["effect"] == "thermal" for e in applicable) and np.isfinite(temperature).any():
            # the thermal terms' range of validity: predict notes temperatures beyond it
            stats_t = {"temperature_min_c": float(np.nanmin(temperature)),
                       "temperature_max_c": float(np.nanmax(temperature))}
        applied = wh.register_model(
            machine_id,
            f"{base_method}+effects",
            extended.to_dict(),
            run_ids=list(record.get("run_ids", [])),
            noise_um=float(result.noise_um),
            stats={
                "cv_before_rms_um": report["error_before_um"]["rms"],
                "cv_after_rms_um": after["rms"],
                "n_effects": float(len(effects)),
                **stats_t,
            },
            parent_version=int(record["version"]),
            effects=effects,
        )
        report["applied_version"] = applied
    files = []
    if report_dir:
        from reports.diagnosis import EffectEvidence, write_report

        order = result.meas.order
        evidence = []
        for effect in result.effects:
            rows = np.zeros(len(columns["error_um"]), bool)
            rows[order[effect.rows]] = True
            evidence.append(EffectEvidence(result.extended_model(without=[effect.candidate.key]), rows,
                                           effect.term, effect.candidate.plot))
        files = write_report(report_dir, report, columns, result.base_model(), result.extended_model(), evidence)
    return DiagnoseOutcome(report, applied, files)
