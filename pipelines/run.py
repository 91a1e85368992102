"""Running the definitions in-process: what ``truerail demo`` and the tests use.

The landing sensor is evaluated exactly as the daemon would, and each run it requests is executed
in this process against the persistent instance under the Truerail home.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import dagster as dg

from pipelines.definitions import ASSETS, CHECKS, build_definitions
from pipelines.ingest.sensors import landing_sensor
from pipelines.instance import instance_for
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource


#: In-process runs log to the console at WARNING: the demo prints its own summary, and every
#: event stays in the instance's event log for the UI.
QUIET_LOGS = {"loggers": {"console": {"config": {"log_level": "WARNING"}}}}


@dataclass
class LandingRuns:
    """What one evaluation of the landing sensor triggered."""

    partitions_added: list[str] = field(default_factory=list)
    succeeded: list[str] = field(default_factory=list)  # partition keys (or asset names)
    failed: list[str] = field(default_factory=list)
    results: list[dg.ExecuteInProcessResult] = field(default_factory=list)


def process_landing(home: str, instance: dg.DagsterInstance | None = None) -> LandingRuns:
    """Evaluate the landing sensor once and execute every run it requests, in this process."""
    defs = build_definitions(home)
    instance = instance or instance_for(home)
    cursor_key = "truerail/landing_sensor_cursor"
    cursor = instance.run_storage.get_cursor_values({cursor_key}).get(cursor_key)
    resources = {"warehouse": WarehouseResource(home=home)}
    context = dg.build_sensor_context(instance=instance, cursor=cursor, definitions=defs, resources=resources)
    result = landing_sensor(context)
    out = LandingRuns()
    if not isinstance(result, dg.SensorResult):
        return out
    for request in result.dynamic_partitions_requests or []:
        instance.add_dynamic_partitions(machines.name, list(request.partition_keys))
        out.partitions_added.extend(request.partition_keys)
    for request in result.run_requests or []:
        outcome = dg.materialize(
            [*ASSETS, *CHECKS],
            selection=request.asset_selection,
            partition_key=request.partition_key,
            run_config={**dict(request.run_config or {}), **QUIET_LOGS},
            tags=dict(request.tags),
            instance=instance,
            resources=resources,
            raise_on_error=False,
        )
        out.results.append(outcome)
        name = request.partition_key or "unattributed"
        (out.succeeded if outcome.success else out.failed).append(name)
    if result.cursor is not None:
        instance.run_storage.set_cursor_values({cursor_key: result.cursor})
    return out
