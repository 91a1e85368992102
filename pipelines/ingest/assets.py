"""Measurements per machine: landing files -> validated runs in the warehouse."""


import dagster as dg

from pipelines.ingest import landing
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource


class IngestConfig(dg.Config):
    """Which files to ingest for this machine.

    ``files`` empty (a manual materialisation from the UI) means every landing file that mentions
    the machine; the landing sensor passes the new or changed files explicitly.
    """

    files: list[str] = []


def machine_metadata(wh, machine_id: str) -> dict[str, dg.MetadataValue]:
    """Numeric metadata describing one machine's stored measurements (plotted by the UI)."""
    (row,) = wh.sql(
        "SELECT count(*) AS n_runs, coalesce(sum(n_points), 0) AS n_points,"
        " count(*) FILTER (WHERE test = 'straightness') AS n_straightness_runs,"
        " count(*) FILTER (WHERE test = 'diagonal') AS n_diagonal_runs"
        " FROM runs WHERE machine_id = ?",
        [machine_id],
    )[1]
    n_runs, n_points, n_straight, n_diag = (int(v) for v in row)
    return {
        "n_runs": dg.MetadataValue.int(n_runs),
        "n_points": dg.MetadataValue.int(n_points),
        "n_straightness_runs": dg.MetadataValue.int(n_straight),
        "n_diagonal_runs": dg.MetadataValue.int(n_diag),
    }


def report_metadata(report) -> dict[str, dg.MetadataValue]:
    """Numeric metadata of one ingest call: files seen and refused."""
    return {
        "n_files": dg.MetadataValue.int(len(report.files)),
        "n_files_refused": dg.MetadataValue.int(sum(o.status == "refused" for o in report.files)),
    }


@dg.asset(
    partitions_def=machines,
    group_name="ingest",
    kinds={"parquet", "duckdb"},
    description=(
        "One machine's validated measurement runs (format v1) in the warehouse. Each landing file "
        "is validated whole and lands atomically or is refused and quarantined with its reason."
    ),
)
def measurements(
    context: dg.AssetExecutionContext, config: IngestConfig, warehouse: WarehouseResource
) -> dg.MaterializeResult:
    wh = warehouse.get()
    machine_id = context.partition_key
    files = config.files or landing.files_for_machine(wh.layout.landing_dir, machine_id)
    report = wh.ingest(files)
    for outcome in report.files:
        if outcome.status == "refused":
            context.log.warning(f"refused {outcome.path}: {outcome.reason}")
    meta = machine_metadata(wh, machine_id)
    if meta["n_runs"].value == 0:
        raise dg.Failure(
            description=f"no valid run of machine {machine_id} in the warehouse",
            metadata={"refused": dg.MetadataValue.json([o.reason for o in report.files if o.reason])},
        )
    meta.update(report_metadata(report))
    meta.update(
        {
            "n_runs_new": dg.MetadataValue.int(sum(o.n_runs_new for o in report.files)),
            "n_points_new": dg.MetadataValue.int(sum(o.n_points_new for o in report.files)),
        }
    )
    return dg.MaterializeResult(metadata=meta)


@dg.asset(
    group_name="ingest",
    kinds={"duckdb"},
    description=(
        "Landing files whose machine could not even be read: ingested so that they are refused "
        "with the reader's reason and kept in the quarantine for an operator to fix."
    ),
)
def unattributed_files(
    context: dg.AssetExecutionContext, config: IngestConfig, warehouse: WarehouseResource
) -> dg.MaterializeResult:
    wh = warehouse.get()
    files = config.files or [f.path for f in landing.scan(wh.layout.landing_dir) if not f.machines]
    report = wh.ingest(files)
    for outcome in report.files:
        context.log.warning(f"{outcome.status} {outcome.path}: {outcome.reason}")
    return dg.MaterializeResult(metadata=report_metadata(report))
