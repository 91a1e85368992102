"""The fleet's recalibration schedule, refreshed after the models it is computed from."""

import dagster as dg

from pipelines.modeling.assets import error_model
from pipelines.resources import WarehouseResource


@dg.asset(
    deps=[error_model],
    group_name="fleet",
    kinds={"duckdb"},
    description=(
        "When each machine is due for recalibration: its fastest significant drift between model "
        "versions reaching the tolerance, at the latest the maximum interval (SQL view recalibration)."
    ),
)
def recalibration_schedule(warehouse: WarehouseResource) -> dg.MaterializeResult:
    from service.fleet import DUE_SOON_DAYS, recalibration_schedule as schedule

    s = schedule(warehouse.get())
    soonest = s.rows[0] if s.rows else None
    return dg.MaterializeResult(metadata={
        "n_machines": dg.MetadataValue.int(len(s.rows)),
        "n_overdue": dg.MetadataValue.int(len(s.overdue)),
        f"n_due_within_{DUE_SOON_DAYS}_days": dg.MetadataValue.int(len(s.due_soon)),
        "max_drift_um_per_year": dg.MetadataValue.float(max((r["drift_um_per_year"] for r in s.rows), default=0.0)),
        "days_to_next_due": dg.MetadataValue.int(soonest["days_left"] if soonest else 0),
        "next_due_machine": dg.MetadataValue.text(soonest["machine_id"] if soonest else "-"),
        "schedule": dg.MetadataValue.md(s.markdown()),
    })
