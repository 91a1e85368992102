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


#: 06:00: after the nightly refits, before the morning shift plans the day's calibration visits.
FLEET_SCHEDULE_CRON = "0 6 * * *"

fleet_schedule_job = dg.define_asset_job(
    "fleet_recalibration",
    selection=[dg.AssetKey("recalibration_schedule")],
    description="Refresh the fleet's recalibration schedule from the model history.",
)


@dg.schedule(
    cron_schedule=FLEET_SCHEDULE_CRON,
    job=fleet_schedule_job,
    default_status=dg.DefaultScheduleStatus.RUNNING,
    description="Every morning, the fleet's recalibration schedule after the nightly refits.",
)
def morning_fleet_schedule(context: dg.ScheduleEvaluationContext):
    return dg.RunRequest(run_key=context.scheduled_execution_time.strftime("%Y-%m-%d"))
