"""Measurement campaigns: the runs of one calibration visit, told apart by time.

A machine is re-measured every few months and changes slowly in between (drift), so a model
describes the machine as one campaign found it: fitting the runs of several campaigns together
would average states months apart, and a diagnosis could mistake the drift between them for an
effect (e.g. a thermal one, when the campaigns ran at different temperatures). The model is
therefore fitted on the latest campaign, per kind of run: a component (or diagonal) that a later
visit did not re-measure keeps the runs of its own latest campaign (:func:`latest_campaign`).
The earlier campaigns stay in the warehouse, and their models are the versions registered when
they were current.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

#: Runs closer in time than this belong to one campaign, days. Measuring the six straightness
#: components and the diagonals of a large machine takes a few days of set-ups (more across a
#: weekend or with production in between); re-verification campaigns are months apart (ISO 230-1
#: leaves the interval to the user; quarterly to yearly is common). Two weeks separates the two
#: with a wide margin on both sides.
CAMPAIGN_GAP_DAYS = 14.0

_US_PER_DAY = 86_400e6


def measured_at_us(values) -> np.ndarray | None:
    """(n,) float microseconds since the epoch (UTC) of a ``measured_at`` column given as
    datetime64 or as numbers (``table_columns``' microseconds); NaN where missing; None when the
    values are neither."""
    t = np.asarray(values)
    if np.issubdtype(t.dtype, np.datetime64):
        us = t.astype("datetime64[us]")
        return np.where(np.isnat(us), np.nan, us.astype(np.int64).astype(float))
    try:
        return t.astype(float)
    except (TypeError, ValueError):
        return None


def iso_utc(us: float) -> str:
    """ISO 8601 UTC text of a time in microseconds since the epoch."""
    return f"{np.datetime64(int(us), 'us')}Z"


def campaign_of_rows(measured_at_us: np.ndarray, run: np.ndarray) -> np.ndarray:
    """Campaign index (0 = earliest) of every row.

    Parameters
    ----------
    measured_at_us : (n,) int, microseconds since the epoch (UTC).
    run : (n,) int, dense run index (a run is never split between campaigns).

    Returns
    -------
    (n,) int campaign index.
    """
    t = np.asarray(measured_at_us, dtype=np.int64)
    run = np.asarray(run)
    n_runs = int(run.max()) + 1 if run.size else 0
    start = np.full(n_runs, np.iinfo(np.int64).max)
    end = np.full(n_runs, np.iinfo(np.int64).min)
    np.minimum.at(start, run, t)
    np.maximum.at(end, run, t)
    order = np.argsort(start, kind="stable")
    # A new campaign starts where a run begins more than the gap after every earlier run ended.
    latest_end = np.maximum.accumulate(end[order])
    gap_days = (start[order][1:] - latest_end[:-1]) / _US_PER_DAY
    label_sorted = np.concatenate([[0], np.cumsum(gap_days > CAMPAIGN_GAP_DAYS)])
    label = np.empty(n_runs, dtype=int)
    label[order] = label_sorted
    return label[run]


def _joined(columns: Mapping[str, np.ndarray], *names: str) -> np.ndarray:
    """(n,) the string columns ``names`` joined per row with a unit separator (a grouping key)."""
    out = np.asarray(columns[names[0]]).astype(str)
    for name in names[1:]:
        out = np.char.add(np.char.add(out, "\x1f"), np.asarray(columns[name]).astype(str))
    return out


def latest_campaign(columns: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """The rows of one machine's v1 columns that describe it now: for every kind of run (test,
    axis, direction: a straightness component, a diagonal), the runs of the latest campaign
    that measured that kind.

    Usually that is the latest campaign whole. A later visit that re-measured only some kinds
    (one axis re-checked after a repair) replaces those kinds and leaves the others to their own
    latest campaign: taking the latest campaign alone would drop every component it did not
    measure from the model. ``measured_at`` must be microseconds since the epoch (as
    ``service.modeling.table_columns`` gives it).

    Returns the filtered columns and ``{"n_campaigns", "campaign_first_at_us",
    "campaign_last_at_us", "n_rows_earlier_campaigns", "n_kinds_from_earlier_campaigns"}``: the
    time span of the rows kept, the rows left out, and the kinds of run taken from a campaign
    before the latest.
    """
    t = np.asarray(columns["measured_at"], dtype=np.int64)
    _, run = np.unique(_joined(columns, "machine_id", "run_id"), return_inverse=True)
    label = campaign_of_rows(t, run.ravel())
    kinds, k = np.unique(_joined(columns, "test", "axis", "direction"), return_inverse=True)
    newest = np.full(kinds.size, -1)
    np.maximum.at(newest, k, label)
    keep = label == newest[k]
    info = {
        "n_campaigns": float(label.max() + 1),
        "campaign_first_at_us": float(t[keep].min()),
        "campaign_last_at_us": float(t[keep].max()),
        "n_rows_earlier_campaigns": float((~keep).sum()),
        "n_kinds_from_earlier_campaigns": float(np.sum(newest < label.max())),
    }
    return {name: np.asarray(v)[keep] for name, v in columns.items()}, info
