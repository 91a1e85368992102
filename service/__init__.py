"""Use cases that join the warehouse and the numerics: what both the ``truerail`` command and the
Dagster assets call, so that neither holds business logic of its own."""
