"""Compensation tables for machine controls: sampled from a model (``tables``), written in a
controller's format (``formats``)."""

from exporters.formats import FORMATS
from exporters.tables import DEFAULT_MAX_CORRECTION_UM, Table, UnsafeTableError, build_tables, term_summaries

__all__ = ["FORMATS", "DEFAULT_MAX_CORRECTION_UM", "Table", "UnsafeTableError", "build_tables", "term_summaries"]
