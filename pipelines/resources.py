"""Resources: the warehouse handle every asset shares."""

from __future__ import annotations

import dagster as dg

from warehouse import Warehouse


class WarehouseResource(dg.ConfigurableResource):
    """The Truerail warehouse (Parquet + DuckDB + model registry) under ``home``.

    ``home`` empty means ``$TRUERAIL_HOME`` else ``./.truerail``, as for the ``truerail`` command.
    The warehouse opens short DuckDB connections and serialises writers with a file lock, so
    several runs may share it; Dagster's run queue (``dagster.yaml``) also limits writer runs.
    """

    home: str = ""

    def get(self) -> Warehouse:
        return Warehouse(self.home or None)
