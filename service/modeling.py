"""Fit a machine's error model from its stored runs and register it as a new version."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa


@dataclass(frozen=True)
class FitOutcome:
    machine_id: str
    version: int
    method: str
    noise_um: float
    n_runs: int
    figures: dict[str, float] = field(default_factory=dict)


def table_columns(table: pa.Table) -> dict[str, np.ndarray]:
    """v1 columns of ``table`` as numpy arrays (strings as object arrays; nulls as NaN / None)."""
    out = {}
    for name in table.column_names:
        column = table.column(name)
        if pa.types.is_floating(column.type):
            out[name] = column.to_numpy(zero_copy_only=False).astype(float)
        elif pa.types.is_timestamp(column.type):
            out[name] = column.cast(pa.int64()).to_numpy(zero_copy_only=False)
        else:
            out[name] = np.asarray(column.to_pylist(), dtype=object)
    return out


def machine_columns(wh, machine_id: str) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """The latest campaign of ``machine_id`` per kind of run (``fitting.campaigns.latest_campaign``)
    as numpy columns, and the campaign figures."""
    from fitting.campaigns import latest_campaign

    return latest_campaign(table_columns(wh.points(machine_id)))


@dataclass(frozen=True)
class PendingFit:
    """A fitted model not yet registered (so that several machines can be fitted first and
    registered only when every fit succeeded)."""

    machine_id: str
    method: str
    model: dict
    run_ids: list
    noise_um: float
    figures: dict
    #: the fit's notes on what it left out (isolated reading errors, fitting.fit_machine)
    outliers: tuple = ()


def fit_model(wh, machine_id: str, method: str | None = None) -> PendingFit:
    """Fit ``machine_id`` from the straightness runs of its latest campaign; writes nothing.

    Only the latest measurement campaign of each kind of run is used (``fitting.campaigns``: the
    model describes the machine as it is now, not an average over months of drift). The diagonal runs are not used
    by the fit: they measure the error before and after the model's correction (``holdout_*``
    figures, stored with the version's statistics).
    """
    from fitting import DEFAULT_METHOD, fit_machine
    from fitting.holdout import diagonal_holdout

    columns, campaign = machine_columns(wh, machine_id)
    fit = fit_machine(columns, method=method or DEFAULT_METHOD)
    figures = {k: float(v) for k, v in fit.stats.items() if isinstance(v, (int, float, np.floating, np.integer))}
    figures.update(campaign)
    figures.update(_component_measured_until(columns))
    holdout = diagonal_holdout(columns, fit.model.predict)
    if holdout:
        figures.update(holdout)
    return PendingFit(machine_id, fit.method, fit.model.to_dict(), list(fit.run_ids), float(fit.noise_um), figures,
                      tuple(w for w in fit.warnings if "reading error" in w))


def _component_measured_until(columns) -> dict[str, float]:
    """``{"<PQ>.measured_until_us": last measured_at of component PQ's straightness runs}``: with
    components from different campaigns (``latest_campaign``), each one's drift rate and
    recalibration date follow its own measurement, not the version's latest run."""
    straight = np.asarray(columns["test"]) == "straightness"
    comp = np.char.add(np.asarray(columns["axis"]).astype(str), np.asarray(columns["direction"]).astype(str))[straight]
    t = np.asarray(columns["measured_at"], dtype=np.int64)[straight]
    return {f"{c}.measured_until_us": float(t[comp == c].max()) for c in np.unique(comp)}


def register(wh, pending: PendingFit) -> FitOutcome:
    """Register a fitted model as the machine's next version (idempotent for equal content)."""
    version = wh.register_model(
        pending.machine_id,
        pending.method,
        pending.model,
        run_ids=pending.run_ids,
        noise_um=pending.noise_um,
        stats=pending.figures,
    )
    return FitOutcome(pending.machine_id, version, pending.method, pending.noise_um, len(pending.run_ids),
                      pending.figures)


def fit_and_register(wh, machine_id: str, method: str | None = None) -> FitOutcome:
    """:func:`fit_model` then :func:`register`."""
    return register(wh, fit_model(wh, machine_id, method))
