"""Nightly refit of every machine's model."""

from __future__ import annotations

import dagster as dg

from pipelines.partitions import machines

#: 02:00 local plant time: after the day's measurement files have landed, before the morning shift.
NIGHTLY_REFIT_CRON = "0 2 * * *"

nightly_refit_job = dg.define_asset_job(
    "nightly_refit",
    selection=[dg.AssetKey("error_model"), dg.AssetKey("machine_diagnosis")],
    tags={"truerail/warehouse-writer": "1"},
    description="Refit, register and diagnose the error model of one machine (one run per machine).",
)


@dg.schedule(
    cron_schedule=NIGHTLY_REFIT_CRON,
    job=nightly_refit_job,
    default_status=dg.DefaultScheduleStatus.RUNNING,
    description="Every night, one refit run per known machine.",
)
def nightly_refit(context: dg.ScheduleEvaluationContext):
    keys = context.instance.get_dynamic_partitions(machines.name)
    if not keys:
        return dg.SkipReason("no machine has landed yet")
    night = context.scheduled_execution_time.strftime("%Y-%m-%d")
    return [dg.RunRequest(run_key=f"{key}:{night}", partition_key=key) for key in sorted(keys)]
