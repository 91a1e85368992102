"""Error model per machine: validated measurements -> a fitted, registered model version."""


import dagster as dg

from pipelines.ingest.assets import measurements
from pipelines.partitions import machines
from pipelines.resources import WarehouseResource


class FitConfig(dg.Config):
    """``method``: a name of ``fitting.METHODS`` (empty = the project's default method)."""

    method: str = ""


@dg.asset(
    partitions_def=machines,
    deps=[measurements],
    group_name="modeling",
    kinds={"python", "json"},
    description=(
        "The machine's spatial straightness error model (six components, superposed), fitted from "
        "all its straightness runs and registered as a new immutable version."
    ),
)
def error_model(
    context: dg.AssetExecutionContext, config: FitConfig, warehouse: WarehouseResource
) -> dg.MaterializeResult:
    from service.modeling import fit_and_register

    result = fit_and_register(warehouse.get(), context.partition_key, method=config.method or None)
    meta: dict[str, dg.MetadataValue] = {
        "version": dg.MetadataValue.int(result.version),
        "method": dg.MetadataValue.text(result.method),
        "noise_um": dg.MetadataValue.float(result.noise_um),
        "n_runs": dg.MetadataValue.int(result.n_runs),
    }
    for name, value in sorted(result.figures.items()):
        meta[name] = dg.MetadataValue.float(float(value))
    return dg.MaterializeResult(metadata=meta)
