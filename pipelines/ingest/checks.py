"""Blocking checks in front of fitting: a machine's stored data must conform to format v1."""


import warnings

import dagster as dg

# Per-partition asset checks are a Dagster preview feature that this project relies on on
# purpose (one GX verdict per machine); the warning says nothing a user can act on.
warnings.filterwarnings("ignore", message="Specifying a partitions_def on an AssetCheckSpec")

from pipelines.ingest.assets import measurements
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource


@dg.asset_check(
    asset=measurements,
    blocking=True,
    partitions_def=machines,
    description=(
        "Great Expectations suite of format v1 over every stored point of the machine "
        "(vocabularies, ids, finite numbers, error in um, per-run geometry). Blocking: a failure "
        "stops the fit of this machine."
    ),
)
def conforms_to_v1(
    context: dg.AssetCheckExecutionContext, warehouse: WarehouseResource
) -> dg.AssetCheckResult:
    from schemas.expectations import run_suite

    table = warehouse.get().points(context.partition_key)
    result = run_suite(table)
    return dg.AssetCheckResult(
        passed=bool(result.success),
        severity=dg.AssetCheckSeverity.ERROR,
        description=None if result.success else "; ".join(result.failures[:5]),
        metadata={
            "n_rows": dg.MetadataValue.int(int(result.n_rows)),
            "n_failures": dg.MetadataValue.int(len(result.failures)),
            "failures": dg.MetadataValue.json(list(result.failures[:20])),
        },
    )


@dg.asset_check(
    asset=measurements,
    partitions_def=machines,
    description="Every run has a forward and a reverse pass (needed to see reversal errors).",
)
def runs_are_bidirectional(
    context: dg.AssetCheckExecutionContext, warehouse: WarehouseResource
) -> dg.AssetCheckResult:
    wh = warehouse.get()
    _, rows = wh.sql(
        "SELECT run_id FROM runs WHERE machine_id = ? AND (n_forward = 0 OR n_reverse = 0) ORDER BY run_id",
        [context.partition_key],
    )
    one_pass = [r[0] for r in rows]
    return dg.AssetCheckResult(
        passed=not one_pass,
        severity=dg.AssetCheckSeverity.WARN,
        metadata={
            "n_one_pass_runs": dg.MetadataValue.int(len(one_pass)),
            "one_pass_runs": dg.MetadataValue.json(one_pass[:50]),
        },
    )
