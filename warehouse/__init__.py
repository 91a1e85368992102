"""Truerail warehouse: the only code that knows where data lives.

Home layout (``layout``), DuckDB access (``db``), validated idempotent atomic ingest (``ingest``)
and the model registry (``registry``), behind one object::

    from warehouse import Warehouse
    wh = Warehouse()                     # explicit home > $TRUERAIL_HOME > ./.truerail
    report = wh.ingest(["landing/"])     # IngestReport(files=[FileOutcome, ...])
    table = wh.points("M01")             # pa.Table, POINT_SCHEMA + ingested_at
    cols, rows = wh.sql("SELECT count(*) FROM points")
"""

from .api import ReadOnlySQLError, UnknownMachineError, Warehouse
from .db import WarehouseBusy
from .ingest import FileOutcome, IngestReport
from .layout import Layout, resolve_home
from .registry import ModelIntegrityError, UnknownModelError

__all__ = [
    "Warehouse", "IngestReport", "FileOutcome", "Layout", "resolve_home", "WarehouseBusy",
    "ReadOnlySQLError", "UnknownMachineError", "UnknownModelError", "ModelIntegrityError",
]
