"""Dagster definitions for Truerail: one folder per domain, thin assets that call library code.

- ``ingest/``   landing folder -> validated measurements per machine (+ blocking GX checks, sensor)
- ``modeling/`` measurements -> registered error model per machine (+ nightly refit)

``pipelines.definitions.defs`` is what ``dagster dev`` / ``dg dev`` load (see ``pyproject.toml``).
"""
