"""The fleet's recalibration schedule (view ``recalibration``), summarised for the Dagster UI."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

#: Horizon of "due soon", days: a month's notice to book a calibration visit.
DUE_SOON_DAYS = 30


@dataclass
class FleetSchedule:
    """One row per machine with a registered model, soonest due first."""

    rows: list[dict]
    today: dt.date

    @property
    def overdue(self) -> list[dict]:
        return [r for r in self.rows if r["days_left"] < 0]

    @property
    def due_soon(self) -> list[dict]:
        return [r for r in self.rows if 0 <= r["days_left"] <= DUE_SOON_DAYS]

    def markdown(self) -> str:
        lines = ["| machine | due | days left | due component | fastest drift | um/year | last campaign |",
                 "|---|---|---|---|---|---|---|"]
        for r in self.rows:
            drift = f"{r['drift_um_per_year']:.1f}" if r["drift_um_per_year"] else "none significant"
            lines.append(f"| {r['machine_id']} | {r['due_at']:%Y-%m-%d} | {r['days_left']} | {r['due_component']} | "
                         f"{r['fastest_component'] or '-'} | {drift} | {r['last_campaign_at']:%Y-%m-%d} |")
        return "\n".join(lines)


def recalibration_schedule(wh, today: dt.date | None = None) -> FleetSchedule:
    """Every machine's next calibration date from the ``recalibration`` view, with the days left
    from ``today`` (default: the current UTC date)."""
    today = today or dt.datetime.now(dt.timezone.utc).date()
    cols, rows = wh.sql(
        "SELECT machine_id, due_at, due_component, fastest_component, drift_um_per_year, last_campaign_at "
        "FROM recalibration ORDER BY due_at, machine_id"
    )
    out = []
    for machine_id, due_at, due_comp, comp, drift, last in rows:
        due = due_at.date() if isinstance(due_at, dt.datetime) else due_at
        out.append({"machine_id": machine_id, "due_at": due_at, "days_left": (due - today).days,
                    "due_component": due_comp, "fastest_component": comp,
                    "drift_um_per_year": float(drift or 0.0), "last_campaign_at": last})
    return FleetSchedule(out, today)
