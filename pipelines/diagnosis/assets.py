"""Diagnosis per machine: the fitted model's residual -> effects found, error before and after."""

import dagster as dg

from pipelines.modeling.assets import error_model
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource


class DiagnosisConfig(dg.Config):
    """``apply``: register the model with the effects found as a new version."""

    apply: bool = False


def _num(v) -> float:
    """A report number for the UI's plots; NaN where the report has none (not measurable)."""
    return float("nan") if v is None else float(v)


def _in_time(report: dict) -> list[dict]:
    """The ``passes`` of the report's signs entries whose pattern is noise correlated in time."""
    return [u["passes"] for u in report.get("unexplained") or []
            if u.get("test") == "signs" and (u.get("passes") or {}).get("pattern") == "in_time"]


@dg.asset(
    partitions_def=machines,
    deps=[error_model],
    group_name="diagnosis",
    kinds={"python", "json"},
    description=(
        "The closed loop: the current model's residual on every run, the effects it lacks "
        "(squareness, thermal, reversal, periodic, load, abbe, positioning), cross-validated error before and after."
    ),
)
def machine_diagnosis(
    context: dg.AssetExecutionContext, config: DiagnosisConfig, warehouse: WarehouseResource
) -> dg.MaterializeResult:
    from service.diagnose import diagnose_machine

    outcome = diagnose_machine(warehouse.get(), context.partition_key, apply=config.apply)
    report = outcome.report
    not_testable = report["method"].get("not_testable") or {}
    meta = {
        "model_version": dg.MetadataValue.int(int(report["model_version"])),
        "n_effects": dg.MetadataValue.int(len(report["effects"])),
        "effects": dg.MetadataValue.text(
            ", ".join(f"{e['effect']} {e.get('plane') or e.get('component')}"
                      + ("" if e["evidence"].get("identifiable", True) else " (not identifiable)")
                      for e in report["effects"]) or "none"
        ),
        "error_before_rms_um": dg.MetadataValue.float(_num(report["error_before_um"]["rms"])),
        "error_after_rms_um": dg.MetadataValue.float(_num(report["error_after_um"]["rms"])),
        "error_before_max_um": dg.MetadataValue.float(_num(report["error_before_um"]["max"])),
        "error_after_max_um": dg.MetadataValue.float(_num(report["error_after_um"]["max"])),
        "noise_um": dg.MetadataValue.float(float(report.get("noise_um", float("nan")))),
        "n_unexplained": dg.MetadataValue.int(len(report.get("unexplained") or [])),
        # kinds of run whose residual is noise correlated in time (in the passes' sum and
        # difference alike: air turbulence, vibration), and the largest such lag-1 correlation
        "n_kinds_noise_correlated_in_time": dg.MetadataValue.int(len(_in_time(report))),
        "noise_lag1_autocorrelation_max": dg.MetadataValue.float(
            max((p["difference_lag1_autocorrelation"] for p in _in_time(report)), default=float("nan"))),
        # median drift rate of the runs while measured, um/h (NaN: no drift in the runs)
        "measurement_drift_um_per_h": dg.MetadataValue.float(
            _num((report.get("measurement_drift") or {}).get("rate_um_per_h", {}).get("median"))),
        # isolated reading errors left out of the fits (a run's passes disagree at one target)
        "n_outliers": dg.MetadataValue.int(len((report.get("outliers") or {}).get("points") or [])),
        # groups of runs (kind, instrument) weighted by their own noise, and the largest ratio
        # of a weighted group's noise to the reference group's, either way (1: none weighted)
        "n_noise_groups_weighted": dg.MetadataValue.int(
            sum(g["weight"] != 1.0 for g in report.get("noise_by_instrument") or [])),
        "largest_noise_ratio": dg.MetadataValue.float(
            max((max(g["weight"], 1.0 / g["weight"]) for g in report.get("noise_by_instrument") or []), default=1.0)),
        "n_not_identifiable": dg.MetadataValue.int(
            sum(not e["evidence"].get("identifiable", True) for e in report["effects"])
        ),
        "n_effects_not_testable": dg.MetadataValue.int(len(not_testable)),
        "not_testable": dg.MetadataValue.text(", ".join(not_testable) or "none"),
        "report": dg.MetadataValue.json(report),
    }
    if outcome.applied_version is not None:
        meta["applied_version"] = dg.MetadataValue.int(outcome.applied_version)
    return dg.MaterializeResult(metadata=meta)
