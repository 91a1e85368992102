"""The Dagster code location of Truerail (``dagster dev`` / ``dg dev`` load ``defs``)."""

from __future__ import annotations

import dagster as dg

from pipelines.diagnosis.assets import machine_diagnosis
from pipelines.fleet.assets import recalibration_schedule
from pipelines.ingest.assets import measurements, unattributed_files
from pipelines.ingest.checks import conforms_to_v1, runs_are_bidirectional
from pipelines.ingest.sensors import landing_sensor
from pipelines.modeling.assets import error_model
from pipelines.modeling.schedules import fleet_schedule_job, morning_fleet_schedule, nightly_refit, nightly_refit_job
from pipelines.resources import WarehouseResource

ASSETS = [measurements, unattributed_files, error_model, machine_diagnosis, recalibration_schedule]
CHECKS = [conforms_to_v1, runs_are_bidirectional]


def build_definitions(home: str = "") -> dg.Definitions:
    """Definitions bound to the warehouse under ``home`` (empty: ``$TRUERAIL_HOME`` / ``./.truerail``)."""
    return dg.Definitions(
        assets=ASSETS,
        asset_checks=CHECKS,
        jobs=[nightly_refit_job, fleet_schedule_job],
        sensors=[landing_sensor],
        schedules=[nightly_refit, morning_fleet_schedule],
        resources={"warehouse": WarehouseResource(home=home)},
    )


defs = build_definitions()
