"""Measurement: what a v1 file's ``error_um`` contains (contracts §1), from the true field.

- straightness run of PQ, and diagonal runs with direction X/Y/Z:
      error_um = dQ(point) + a + b * s * 1e-3 + noise,
  s (mm) the distance from the run's first target, (a µm, b µrad) the set-up line drawn once per run
  and shared by its forward and reverse passes;
- diagonal with direction 'path': error_um = u · (dx, dy, dz) + c + noise, u the unit vector of the
  run's forward path, c (µm) the laser's unknown zero for the run;
- noise: white Gaussian, sigma = spec.noise_um.

Timing: each target takes a dwell (settling + trigger) plus the move at the measuring feed;
runs are separated by set-up time; work happens in local shifts (07:00-18:00 at the machine's
site). Temperature at a point = the run's mean plus a slow shop wander.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import timezone
from typing import Any

import numpy as np
import pyarrow as pa

from .effects import AXES
from .field import TrueField
from .plan import Plan, RunPlan, iso_targets

#: Set-up line of a straightness run: offset a ~ N(0, 5 µm) (where the optics happen to sit) and
#: slope b ~ N(0, 30 µrad) (reflector/beam misalignment, "tens of µrad"), clipped to 3 sigma.
SETUP_OFFSET_SIGMA_UM = 5.0
SETUP_SLOPE_SIGMA_URAD = 30.0
SETUP_CLIP_SIGMAS = 3.0
#: Laser zero of a 'path' diagonal, µm (the counter is zeroed near the start; residual offset).
PATH_ZERO_SIGMA_UM = 2.0
#: Per-target time: dwell (settle + trigger, ISO 230-2 practice) plus the move at the feed.
DWELL_S = (4.0, 8.0)
MEASURING_FEED_MM_PER_MIN = 2000.0
#: Time between passes (turnaround) and between runs (re-aligning the optics), seconds.
TURNAROUND_S = 30.0
SETUP_GAP_S = (10 * 60.0, 35 * 60.0)
#: Local working shift of the measuring crew, hours.
SHIFT_START_H, SHIFT_END_H = 7.0, 18.0
#: Slow shop temperature wander inside a run: amplitude °C and period h (a day-time swing).
TEMP_WANDER_C = 0.15
TEMP_WANDER_PERIOD_H = 8.0
UM_PER_URAD_MM = 1e-3
#: Commanded positions are written at 1 µm (0.001 mm), a CNC's usual input resolution.
POSITION_DECIMALS = 3


@dataclass(frozen=True)
class RunSetup:
    """Unknowns of one run's set-up (recorded in the truth, never in the v1 file)."""

    run_id: str
    a_um: float  # set-up offset (straightness-type) or laser zero (path)
    b_urad: float  # set-up slope (0 for path runs)
    start_at: str
    campaign: int
    t_days: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def point_schema() -> pa.Schema:
    """The v1 Arrow schema (schemas.v1.POINT_SCHEMA)."""
    from schemas.v1 import POINT_SCHEMA

    return POINT_SCHEMA


def _next_working_time(t_us: int, utc_offset_min: int, new_day: bool = False) -> int:
    """Move a UTC µs timestamp forward to the next local shift time if it is outside the shift
    (or, with ``new_day``, to the next shift start in any case)."""
    local_h = ((t_us / 3.6e9) + utc_offset_min / 60.0) % 24.0
    if SHIFT_START_H <= local_h < SHIFT_END_H and not new_day:
        return t_us
    wait_h = (SHIFT_START_H - local_h) % 24.0 or 24.0
    return t_us + int(round(wait_h * 3.6e9))


def measure_with_setups(spec, plan: Plan, rng: np.random.Generator, field: TrueField | None = None):
    """As :func:`measure`, also returning the per-run set-ups: (table, list[RunSetup])."""
    if plan.machine_id != spec.machine_id:
        raise ValueError(f"plan is for machine {plan.machine_id!r}, spec is {spec.machine_id!r}")
    field = field if field is not None else TrueField.from_spec(spec)
    t_us = int(round(plan.start_at.astimezone(timezone.utc).timestamp() * 1e6))
    t_us = _next_working_time(t_us, spec.utc_offset_minutes)
    wander_phase = float(rng.uniform(0.0, 2.0 * np.pi))
    chunks: dict[str, list] = {k: [] for k in ("x", "y", "z", "e", "t", "trav", "temp")}
    meta: list[tuple[RunPlan, int]] = []
    setups = []
    for run in plan.runs:
        t_us = _next_working_time(t_us, spec.utc_offset_minutes, run.run_id in plan.new_day_before)
        cols, t_end = _measure_run(spec, field, plan, run, rng, t_us, wander_phase)
        setups.append(RunSetup(run.run_id, cols.pop("a_um"), cols.pop("b_urad"),
                               _iso(t_us), plan.campaign, plan.t_days))
        for k, v in cols.items():
            chunks[k].append(v)
        meta.append((run, cols["e"].size))
        t_us = t_end + int(rng.uniform(*SETUP_GAP_S) * 1e6)
    n_total = sum(n for _, n in meta)

    def rep(values) -> pa.Array:
        return pa.array(np.repeat(np.asarray(values, dtype=object), [n for _, n in meta]), pa.string())

    schema = point_schema()
    arrays = {
        "machine_id": pa.array(np.full(n_total, spec.machine_id, dtype=object), pa.string()),
        "run_id": rep([r.run_id for r, _ in meta]),
        "measured_at": pa.array(np.concatenate(chunks["t"]) if meta else np.array([], "int64"),
                                pa.int64()).cast(schema.field("measured_at").type),
        "test": rep([r.test for r, _ in meta]),
        "axis": rep([r.axis for r, _ in meta]),
        "direction": rep([r.direction for r, _ in meta]),
        "x_mm": pa.array(_cat(chunks["x"]), pa.float64()),
        "y_mm": pa.array(_cat(chunks["y"]), pa.float64()),
        "z_mm": pa.array(_cat(chunks["z"]), pa.float64()),
        "error_um": pa.array(_cat(chunks["e"]), pa.float64()),
        "travel": pa.array(np.concatenate(chunks["trav"]) if meta else [], pa.string()),
        "temperature_c": pa.array(_cat(chunks["temp"]), pa.float64()),
        "condition": rep([r.condition for r, _ in meta]),
        "instrument": rep([r.instrument for r, _ in meta]),
    }
    table = pa.Table.from_arrays([arrays[f.name] for f in schema], schema=schema)
    return table, setups


def measure(spec, plan: Plan, rng: np.random.Generator) -> pa.Table:
    """Measure every run of ``plan`` on machine ``spec``: a v1 table (schemas.v1.POINT_SCHEMA),
    rows in measurement order (per run: forward pass then reverse pass)."""
    return measure_with_setups(spec, plan, rng)[0]


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)


def _iso(t_us: int) -> str:
    return str(np.datetime64(t_us, "us")) + "+00:00"


def _clipped_normal(rng: np.random.Generator, sigma: float) -> float:
    return float(np.clip(rng.normal(0.0, sigma), -SETUP_CLIP_SIGMAS * sigma, SETUP_CLIP_SIGMAS * sigma))


def _measure_run(spec, field: TrueField, plan: Plan, run: RunPlan, rng: np.random.Generator,
                 t0_us: int, wander_phase: float):
    """All points of one run (vectorised over targets). Returns (columns dict, end time µs)."""
    frac = np.asarray(run.targets if run.targets is not None else iso_targets(run.n_targets, rng))
    start = np.asarray(run.start_mm)
    end = np.asarray(run.end_mm)
    delta = end - start
    length = float(np.linalg.norm(delta))
    # Commanded positions at the control's resolution (POSITION_DECIMALS); s from them.
    fwd_pos = np.round(start + np.outer(frac, delta), POSITION_DECIMALS)  # (n, 3)
    s_fwd = np.linalg.norm(fwd_pos - fwd_pos[0], axis=1)
    n = frac.size
    passes = [(fwd_pos, s_fwd, 1.0)]
    if run.bidirectional:
        passes.append((fwd_pos[::-1], s_fwd[::-1], -1.0))
    pos = np.concatenate([p for p, _, _ in passes])
    s = np.concatenate([q for _, q, _ in passes])
    sign = np.concatenate([np.full(n, g) for _, _, g in passes])
    travel = np.concatenate([np.full(n, "forward" if g > 0 else "reverse", dtype=object) for _, _, g in passes])
    # Timing: dwell + move per target; turnaround between passes.
    steps = np.abs(np.diff(s, prepend=s[0]))
    dt_s = rng.uniform(*DWELL_S, size=s.size) + steps / (MEASURING_FEED_MM_PER_MIN / 60.0)
    if run.bidirectional:
        dt_s[n] += TURNAROUND_S
    t_s = np.cumsum(dt_s)
    t0_ms = int(t0_us) // 1000  # timestamps at ms resolution (what the CSV writer prints)
    t_us = (t0_ms + np.round(t_s * 1e3).astype(np.int64)) * 1000
    temp = run.temperature_c + TEMP_WANDER_C * np.sin(
        2.0 * np.pi * (t_us / 3.6e9) / TEMP_WANDER_PERIOD_H + wander_phase)
    temp = np.round(temp, 3)
    motion = {a: sign * np.sign(delta[i]) for i, a in enumerate(AXES)}
    dx, dy, dz = field.error_um_signed(pos[:, 0], pos[:, 1], pos[:, 2], temperature_c=temp,
                                       condition=run.condition, motion_sign=motion, t_days=plan.t_days)
    d = {"X": dx, "Y": dy, "Z": dz}
    noise = rng.normal(0.0, spec.noise_um, size=s.size)
    if run.direction == "path":
        u = delta / length
        a_um, b_urad = _clipped_normal(rng, PATH_ZERO_SIGMA_UM), 0.0
        e = u[0] * dx + u[1] * dy + u[2] * dz + a_um + noise
    else:
        a_um = _clipped_normal(rng, SETUP_OFFSET_SIGMA_UM)
        b_urad = _clipped_normal(rng, SETUP_SLOPE_SIGMA_URAD)
        e = d[run.direction] + a_um + b_urad * s * UM_PER_URAD_MM + noise
    cols = {"x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "e": e, "t": t_us, "trav": travel,
            "temp": temp, "a_um": a_um, "b_urad": b_urad}
    return cols, int(t_us[-1])
