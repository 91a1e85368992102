"""The Dagster instance that lives under a Truerail home (``<home>/dagster``)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import dagster as dg

#: The project's instance settings (the repository's ``dagster.yaml``).
TEMPLATE = Path(__file__).resolve().parent.parent / "dagster.yaml"


def dagster_home(home: str | Path) -> Path:
    """``<home>/dagster`` with the project's ``dagster.yaml`` in it (created on first use)."""
    path = Path(home).resolve() / "dagster"
    path.mkdir(parents=True, exist_ok=True)
    target = path / "dagster.yaml"
    if not target.exists():
        tmp = target.with_suffix(".yaml.tmp")
        shutil.copyfile(TEMPLATE, tmp)
        os.replace(tmp, target)
    return path


def instance_for(home: str | Path) -> dg.DagsterInstance:
    """A persistent instance under ``home``: the runs of ``truerail demo`` show in ``truerail ui``."""
    path = dagster_home(home)
    os.environ["DAGSTER_HOME"] = str(path)
    return dg.DagsterInstance.from_config(str(path))
