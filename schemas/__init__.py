"""Truerail data contract: interchange format v1 (docs/contracts.md §1).

Public API (docs/DESIGN.md):

- ``schemas.v1.POINT_SCHEMA`` and the vocabularies / tolerances in :mod:`schemas.v1`;
- ``schemas.read_v1(path) -> ReadResult(table, warnings, path)`` for CSV and Parquet;
- ``schemas.validate_table(table, path) -> list[str]`` (warnings) for tables from other code;
- ``schemas.FormatError`` (a ``ValueError``) with ``path, row, column, value, rule``;
- ``schemas.expectations.run_suite(table) -> SuiteResult`` (Great Expectations, imported lazily).

The reader and rules are loaded on first use, so ``import schemas.v1`` costs only pyarrow.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import v1
from .v1 import POINT_SCHEMA

if TYPE_CHECKING:  # pragma: no cover
    from .errors import FormatError
    from .coerce import coerce_table
    from .readers import ReadResult, read_v1
    from .rules import validate_table

_LAZY = {
    "FormatError": "errors",
    "ReadResult": "readers",
    "read_v1": "readers",
    "coerce_table": "coerce",
    "validate_table": "rules",
    "RULES": "errors",
    "run_summary": "rules",
}

__all__ = ["v1", "POINT_SCHEMA", *_LAZY]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'schemas' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value
