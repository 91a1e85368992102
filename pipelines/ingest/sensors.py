"""The landing sensor: new or changed files -> machine partitions -> ingest (and refit) runs."""

from __future__ import annotations

import json

import dagster as dg

from pipelines.ingest import landing
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource

#: How often the landing folder is polled; measurement files arrive a few times a day.
LANDING_POLL_SECONDS = 30


def landing_requests(landing_dir, cursor: str | None, known_partitions: set[str], selection):
    """The sensor's decision, as a plain function (tested without a running daemon).

    Returns ``(run_requests, new_partition_keys, new_cursor)``.
    """
    known = json.loads(cursor) if cursor else {}
    fresh = landing.scan(landing_dir, known)
    by_machine: dict[str, list[landing.LandingFile]] = {}
    unattributed = []
    for f in fresh:
        if not f.machines:
            unattributed.append(f)
        for m in f.machines:
            by_machine.setdefault(m, []).append(f)
    requests = [
        dg.RunRequest(
            run_key=landing.run_key(m, files),
            partition_key=m,
            asset_selection=selection,
            run_config={"ops": {"measurements": {"config": {"files": [f.path for f in files]}}}},
            tags={"truerail/warehouse-writer": "1"},
        )
        for m, files in sorted(by_machine.items())
    ]
    if unattributed:
        requests.append(
            dg.RunRequest(
                run_key=landing.run_key("_unattributed", unattributed),
                asset_selection=[dg.AssetKey("unattributed_files")],
                run_config={
                    "ops": {"unattributed_files": {"config": {"files": [f.path for f in unattributed]}}}
                },
                tags={"truerail/warehouse-writer": "1"},
            )
        )
    new_keys = sorted(set(by_machine) - known_partitions)
    known.update({f.path: f.stamp for f in fresh})
    return requests, new_keys, json.dumps(known, sort_keys=True)


#: What a new file triggers for its machine: ingest and its checks, the refit, the diagnosis.
INGEST_SELECTION = [dg.AssetKey("measurements"), dg.AssetKey("error_model"), dg.AssetKey("machine_diagnosis")]


@dg.sensor(
    minimum_interval_seconds=LANDING_POLL_SECONDS,
    asset_selection=[*INGEST_SELECTION, dg.AssetKey("unattributed_files")],
    default_status=dg.DefaultSensorStatus.RUNNING,
    description="Routes new or changed files in the landing folder to their machines' partitions.",
)
def landing_sensor(context: dg.SensorEvaluationContext, warehouse: WarehouseResource):
    wh = warehouse.get()
    known_partitions = set(context.instance.get_dynamic_partitions(machines.name))
    requests, new_keys, cursor = landing_requests(
        wh.layout.landing_dir, context.cursor, known_partitions, INGEST_SELECTION
    )
    if not requests:
        return dg.SensorResult(skip_reason="no new or changed file in the landing folder", cursor=cursor)
    return dg.SensorResult(
        run_requests=requests,
        dynamic_partitions_requests=[machines.build_add_request(new_keys)] if new_keys else [],
        cursor=cursor,
    )
