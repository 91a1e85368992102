"""Shared fixtures: small simulated fleets (the simulator's truth stays in its own folder)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("GX_ANALYTICS_ENABLED", "False")
# As the truerail command and the Dagster code location do (cli/__init__.py): one BLAS thread.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session")
def small_fleet(tmp_path_factory):
    """Two simulated machines, one campaign each, as v1 files in a landing folder."""
    from simulator import simulate_fleet

    root = tmp_path_factory.mktemp("fleet")
    manifest = simulate_fleet(root / "landing", root / "truth", n_machines=2, seed=7, campaigns=1, file_format="mixed")
    return manifest, root / "landing"
