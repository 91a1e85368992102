"""Simulate machines and fleets: v1 files out, the truth written separately.

The truth (spec, effects, noise, every generating coefficient of the field, per-run set-ups) goes
to its own folder as one JSON per machine; it must never be read by fitting/diagnosis code.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .effects import Abbe, Effect, Load, Periodic, Reversal, Squareness, Thermal
from .field import TrueField
from .io import write_v1
from .machine import MachineSpec, random_machine
from .measure import RunSetup, measure_with_setups
from .plan import NOMINAL_SPACING_MM, default_plan, n_targets_for

TRUTH_FORMAT = "truerail-simulator-truth/1"
#: Default days between campaigns (quarterly recalibration).
DEFAULT_DAYS_BETWEEN = 90.0


@dataclass
class Truth:
    """What the simulator knows about a machine. ``field`` rebuilds the error exactly."""

    spec: MachineSpec
    field: TrueField
    setups: dict[str, RunSetup] = field(default_factory=dict)
    campaigns: list[dict[str, Any]] = field(default_factory=list)

    @property
    def effects(self) -> tuple[Effect, ...]:
        return self.spec.effects

    @property
    def noise_um(self) -> float:
        return self.spec.noise_um

    @property
    def travel_mm(self) -> dict[str, tuple[float, float]]:
        return dict(self.spec.travel_mm)

    @property
    def machine_id(self) -> str:
        return self.spec.machine_id

    def true_error_um(self, table: pa.Table) -> np.ndarray:
        """The noise-free, set-up-free value of each row of a v1 table of this machine, µm (n,).

        Straightness rows and diagonal rows in X/Y/Z: the true deviation along ``direction``;
        'path' rows: the true error projected on the run's forward path direction. Each run's
        axes move as in the measurement (the reversal sign follows each axis's own motion); drift
        is evaluated at the run's campaign time (``setups``; 0 for runs the truth does not know).
        So ``error_um - true_error_um`` is the set-up line (or constant) plus noise.
        """
        return true_error_um(self.field, table, {k: s.t_days for k, s in self.setups.items()})

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": TRUTH_FORMAT,
            "machine_id": self.spec.machine_id,
            "spec": self.spec.to_dict(),
            "noise_um": self.spec.noise_um,
            "travel_mm": {a: list(v) for a, v in self.spec.travel_mm.items()},
            "effects": self.spec.to_dict()["effects"],
            "field": self.field.to_dict(),
            "setups": {k: s.to_dict() for k, s in self.setups.items()},
            "campaigns": list(self.campaigns),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Truth":
        if d.get("format") != TRUTH_FORMAT:
            raise ValueError(f"not a simulator truth file (format {d.get('format')!r}, expected {TRUTH_FORMAT!r})")
        return cls(
            spec=MachineSpec.from_dict(d["spec"]),
            field=TrueField.from_dict(d["field"]),
            setups={k: RunSetup(**v) for k, v in d["setups"].items()},
            campaigns=list(d["campaigns"]),
        )


def true_error_um(field: TrueField, table: pa.Table, t_days: Mapping[str, float] | None = None) -> np.ndarray:
    """True value of each row of a v1 table (see :meth:`Truth.true_error_um`); t_days per run_id."""
    run_ids = np.asarray(table.column("run_id").to_pylist(), dtype=object)
    pos = np.column_stack([table.column(c).to_numpy() for c in ("x_mm", "y_mm", "z_mm")]).astype(float)
    travel = np.asarray(table.column("travel").to_pylist(), dtype=object)
    direction = np.asarray(table.column("direction").to_pylist(), dtype=object)
    temp = table.column("temperature_c").to_numpy(zero_copy_only=False).astype(float)
    temp = np.where(np.isnan(temp), 20.0, temp)
    cond = (np.asarray(table.column("condition").to_pylist(), dtype=object)
            if "condition" in table.column_names else np.full(len(run_ids), "no_load", dtype=object))
    out = np.empty(len(run_ids))
    for run_id in dict.fromkeys(run_ids):
        idx = np.flatnonzero(run_ids == run_id)
        p = pos[idx]
        fwd = travel[idx] == "forward"
        first = p[fwd][0] if fwd.any() else p[0]
        last = p[fwd][np.argmax(np.linalg.norm(p[fwd] - first, axis=1))] if fwd.any() else p[-1]
        delta = last - first
        pass_sign = np.where(fwd, 1.0, -1.0)
        motion = {a: pass_sign * np.sign(delta[i]) for i, a in enumerate("XYZ")}
        d = np.column_stack(field.error_um_signed(
            p[:, 0], p[:, 1], p[:, 2], temperature_c=temp[idx], condition=cond[idx], motion_sign=motion,
            t_days=(t_days or {}).get(run_id, 0.0)))
        if direction[idx[0]] == "path":
            out[idx] = d @ (delta / np.linalg.norm(delta))
        else:
            out[idx] = d[:, "XYZ".index(direction[idx[0]])]
    return out


def _simulate_campaigns(spec: MachineSpec, campaigns: int, days_between: float, seed: int):
    """Per campaign: (plan, table, setups); plus the field."""
    if campaigns < 1:
        raise ValueError(f"campaigns must be >= 1, got {campaigns}")
    fld = TrueField.from_spec(spec)
    out = []
    for k in range(1, campaigns + 1):
        rng = np.random.default_rng([int(seed), k])
        plan = default_plan(spec, campaign=k, t_days=(k - 1) * float(days_between), rng=rng)
        table, setups = measure_with_setups(spec, plan, rng, field=fld)
        out.append((plan, table, setups))
    return fld, out


def _campaign_record(plan, table: pa.Table, file: str | None = None) -> dict[str, Any]:
    return {
        "campaign": plan.campaign, "t_days": plan.t_days, "start_at": plan.start_at.isoformat(),
        "n_runs": len(plan.runs), "n_points": table.num_rows, "file": file,
    }


def simulate_machine(
    spec: MachineSpec, *, campaigns: int = 1, days_between: float = DEFAULT_DAYS_BETWEEN, seed: int = 0
) -> tuple[pa.Table, Truth]:
    """Measure ``campaigns`` default campaigns of a machine, ``days_between`` days apart.

    Returns the v1 table of all campaigns (run ids 'C1-...', 'C2-...') and the Truth.
    ``seed`` drives plans and measurement noise; the shapes come from ``spec.seed``.
    """
    fld, results = _simulate_campaigns(spec, campaigns, days_between, seed)
    table = pa.concat_tables([t for _, t, _ in results])
    setups = {s.run_id: s for _, _, ss in results for s in ss}
    truth = Truth(spec, fld, setups, [_campaign_record(p, t) for p, t, _ in results])
    return table, truth


def random_effects(spec: MachineSpec, rng: np.random.Generator) -> list[Effect]:
    """A plausible random mix of effects for a fleet machine (the default of simulate_fleet).

    30 % of machines get none; the others 1-3 effects of distinct kinds with sizes typical of
    large machines: squareness 15-80 µrad; thermal 0.5-2 µm/°C; reversal 3-10 µm; periodic 2-6 µm
    with a period of 3-6 target spacings (rack-and-pinion / pinion-circumference scale); load
    5-15 µm on an X component; abbe 5-20 µrad with the third axis as offset.
    """
    if rng.uniform() < 0.3:
        return []
    comps = ("XY", "XZ", "YX", "YZ", "ZX", "ZY")
    kinds = ["squareness", "thermal", "reversal", "periodic", "load", "abbe"]
    chosen = rng.choice(len(kinds), size=int(rng.integers(1, 4)), replace=False)
    out: list[Effect] = []
    for i in sorted(chosen):
        kind = kinds[int(i)]
        sgn = float(rng.choice([-1.0, 1.0]))
        comp = str(rng.choice(comps))
        if kind == "squareness":
            out.append(Squareness(str(rng.choice(["XY", "YZ", "ZX"])), round(sgn * rng.uniform(15, 80), 2)))
        elif kind == "thermal":
            out.append(Thermal(comp, round(sgn * rng.uniform(0.5, 2.0), 3)))
        elif kind == "reversal":
            out.append(Reversal(comp, round(sgn * rng.uniform(3, 10), 2)))
        elif kind == "periodic":
            length = spec.length_mm(comp[0])
            spacing = length / (n_targets_for(length, NOMINAL_SPACING_MM) - 1)
            out.append(Periodic(comp, round(spacing * rng.uniform(3, 6), 1), round(rng.uniform(2, 6), 2),
                                round(rng.uniform(0, 2 * np.pi), 3)))
        elif kind == "load":
            out.append(Load(str(rng.choice(["XY", "XZ"])), round(sgn * rng.uniform(5, 15), 2)))
        else:
            out.append(Abbe(comp, round(sgn * rng.uniform(5, 20), 2)))
    return out


@dataclass
class FleetManifest:
    """What simulate_fleet wrote, with exact counts (rows = points).

    files : paths written (str), in order; file_machine / file_points / file_runs per file.
    points_per_machine / runs_per_machine : machine_id -> count over all its campaigns.
    n_points / n_runs : fleet totals (ints); n_points_total / n_runs_total are aliases.
    """

    out_dir: str
    truth_dir: str
    machine_ids: list[str] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    file_machine: dict[str, str] = field(default_factory=dict)
    file_points: dict[str, int] = field(default_factory=dict)
    file_runs: dict[str, int] = field(default_factory=dict)
    points_per_machine: dict[str, int] = field(default_factory=dict)
    runs_per_machine: dict[str, int] = field(default_factory=dict)
    truth_files: dict[str, str] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return sum(self.points_per_machine.values())

    @property
    def n_runs(self) -> int:
        return sum(self.runs_per_machine.values())

    @property
    def n_points_total(self) -> int:
        return self.n_points

    @property
    def n_runs_total(self) -> int:
        return self.n_runs

    @property
    def n_files(self) -> int:
        return len(self.files)

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": self.out_dir, "truth_dir": self.truth_dir, "machine_ids": self.machine_ids,
            "files": self.files, "file_machine": self.file_machine, "file_points": self.file_points,
            "file_runs": self.file_runs, "points_per_machine": self.points_per_machine,
            "runs_per_machine": self.runs_per_machine, "n_points": self.n_points, "n_runs": self.n_runs,
            "truth_files": self.truth_files,
        }


def _is_within(child: Path, parent: Path) -> bool:
    try:
        child.relative_to(parent)
        return True
    except ValueError:
        return False


def simulate_fleet(
    out_dir: str | os.PathLike,
    truth_dir: str | os.PathLike,
    *,
    n_machines: int,
    seed: int,
    campaigns: int = 1,
    days_between: float = DEFAULT_DAYS_BETWEEN,
    effects_per_machine: Callable[[MachineSpec, np.random.Generator], Sequence[Effect]] | None = None,
    file_format: str = "csv",
) -> FleetManifest:
    """Simulate ``n_machines`` random machines (ids M001, M002, ...) and write their files.

    out_dir : gets one v1 file per machine per campaign, '<machine_id>_C<k>.csv|.parquet'.
    truth_dir : gets '<machine_id>.json' (the Truth) and 'manifest.json'; must not be inside out_dir.
    effects_per_machine : callable (spec without effects, rng) -> effects; None = random_effects.
    file_format : 'csv', 'parquet' or 'mixed' (machines alternate: odd index CSV, even Parquet).
    Deterministic in ``seed``.
    """
    out = Path(out_dir).resolve()
    tdir = Path(truth_dir).resolve()
    if _is_within(tdir, out):
        raise ValueError(f"truth_dir {tdir} must not be inside out_dir {out}: the truth must stay apart from the data")
    if file_format not in ("csv", "parquet", "mixed"):
        raise ValueError(f"file_format must be 'csv', 'parquet' or 'mixed', got {file_format!r}")
    if n_machines < 1:
        raise ValueError(f"n_machines must be >= 1, got {n_machines}")
    out.mkdir(parents=True, exist_ok=True)
    tdir.mkdir(parents=True, exist_ok=True)
    choose = effects_per_machine or random_effects
    manifest = FleetManifest(str(out), str(tdir))
    width = max(3, len(str(n_machines)))
    for i in range(n_machines):
        mid = f"M{i + 1:0{width}d}"
        rng = np.random.default_rng([int(seed), i])
        spec = random_machine(mid, rng)
        spec = spec.with_effects(choose(spec, rng))
        fld, results = _simulate_campaigns(spec, campaigns, days_between, int(rng.integers(0, 2**63 - 1)))
        ext = {"csv": "csv", "parquet": "parquet"}.get(file_format) or ("csv" if i % 2 == 0 else "parquet")
        records = []
        setups = {}
        for plan, table, ss in results:
            path = write_v1(table, out / f"{mid}_C{plan.campaign}.{ext}", utc_offset_minutes=spec.utc_offset_minutes)
            n_runs = len(pc.unique(table.column("run_id")))
            manifest.files.append(str(path))
            manifest.file_machine[str(path)] = mid
            manifest.file_points[str(path)] = table.num_rows
            manifest.file_runs[str(path)] = n_runs
            manifest.points_per_machine[mid] = manifest.points_per_machine.get(mid, 0) + table.num_rows
            manifest.runs_per_machine[mid] = manifest.runs_per_machine.get(mid, 0) + n_runs
            records.append(_campaign_record(plan, table, str(path)))
            setups.update({s.run_id: s for s in ss})
        manifest.machine_ids.append(mid)
        truth = Truth(spec, fld, setups, records)
        tpath = tdir / f"{mid}.json"
        _write_json(tpath, truth.to_dict())
        manifest.truth_files[mid] = str(tpath)
    _write_json(tdir / "manifest.json", manifest.to_dict())
    return manifest


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, allow_nan=False))
    os.replace(tmp, path)


def write_truth(truth: Truth, truth_dir: str | os.PathLike) -> Path:
    """Write ``<truth_dir>/<machine_id>.json``."""
    path = Path(truth_dir) / f"{truth.machine_id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_json(path, truth.to_dict())
    return path


def load_truth(truth_dir: str | os.PathLike, machine_id: str) -> Truth:
    """Read ``<truth_dir>/<machine_id>.json``; the field is rebuilt from its stored coefficients."""
    path = Path(truth_dir) / f"{machine_id}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no simulator truth for machine {machine_id!r}")
    return Truth.from_dict(json.loads(path.read_text()))
