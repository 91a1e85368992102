"""Machine specifications: travel, straightness magnitudes, noise, effects, seed.

Magnitude rule (documented here because every simulated fleet depends on it): the peak-to-valley
straightness (after the LS line) of component ``PQ`` is the seed paper's value for that component
scaled by the moving axis's travel L_P,

    pv_um = PAPER_PV_UM[PQ] * (L_P / PAPER_TRAVEL_MM[P]) ** SIZE_EXPONENT * U(0.5, 1.5),

with ``SIZE_EXPONENT = 0.75``: straightness grows with travel, but less than proportionally, because
guideways are assembled from segments that are aligned with each other (a pure random walk of
segment errors would give 0.5, a single bent beam 1 to 2; 0.75 sits between). The random factor
U(0.5, 1.5) spreads a fleet of machines of one size over a factor of 3, as machine builders'
acceptance data do. :func:`paper_machine` uses the paper's values exactly (factor 1).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from .effects import (
    AXES, COMPONENTS, Effect, effect_from_dict, effect_key, effect_name, effect_to_dict, moving_axis,
)

#: Seed paper (Feng et al. 2015), travel of its gantry machine, mm.
PAPER_TRAVEL_MM: dict[str, tuple[float, float]] = {
    "X": (0.0, 14300.0), "Y": (0.0, 3000.0), "Z": (0.0, 2500.0),
}
#: Seed paper, uncompensated straightness per component (P-V after LS line), µm (its results table).
PAPER_PV_UM: dict[str, float] = {
    "XZ": 200.0, "XY": 79.0, "YZ": 52.0, "YX": 25.0, "ZX": 20.0, "ZY": 35.0,
}
#: Exponent of the travel scaling of straightness (see module docstring).
SIZE_EXPONENT = 0.75
#: Spread of a fleet around the scaled paper value (random factor, uniform).
PV_FACTOR_RANGE = (0.5, 1.5)
#: White measurement noise of a laser straightness set-up, µm (1 sigma): 0.5-1.0 µm covers the
#: optics' resolution plus air turbulence over metres of beam path in a workshop.
NOISE_UM_RANGE = (0.5, 1.0)
#: Default slow change (wear, settling) of each straightness shape, P-V µm per year (each
#: component gets this times U(0.5, 1.5)): a few µm/year is typical of a large machine between
#: annual recalibrations.
DEFAULT_DRIFT_UM_PER_YEAR = 3.0
#: Default start of a machine's first campaign (UTC); random machines add up to a year.
DEFAULT_EPOCH = "2026-01-05T07:00:00+00:00"
#: Ranges of random travels, mm (length of each axis), covering mid-size to large gantry machines.
RANDOM_TRAVEL_LENGTH_MM: dict[str, tuple[float, float]] = {
    "X": (2000.0, 16000.0), "Y": (1000.0, 4000.0), "Z": (600.0, 2500.0),
}
#: Site UTC offsets (minutes) drawn for random machines: timestamps are written in local time with
#: an offset, so readers must normalise them to UTC.
SITE_UTC_OFFSETS_MIN = (0, 60, 480, -300)

#: The paper's machine is in China (UTC+8).
PAPER_SITE_UTC_OFFSET_MIN = 480

_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class MachineSpec:
    """Everything that defines a simulated machine (its truth is rebuilt from this exactly).

    machine_id : v1 machine id.
    travel_mm : axis -> (lo, hi) machine coordinates, mm (any origin; lo < hi).
    noise_um : white Gaussian measurement noise, 1 sigma, µm.
    effects : effects beyond straightness (simulator.effects dataclasses).
    seed : seeds every random shape of the machine (components, drift, effects).
    straightness_pv_um : component -> P-V after LS line of its shape at t = 0, µm.
    drift_um_per_year : nominal P-V per year of each component's slow drift shape, µm.
    utc_offset_minutes : offset of the site's local time, used when writing timestamps.
    epoch : ISO timestamp of the start of campaign 1 (t_days = 0).
    """

    machine_id: str
    travel_mm: Mapping[str, tuple[float, float]]
    noise_um: float
    effects: tuple[Effect, ...] = ()
    seed: int = 0
    straightness_pv_um: Mapping[str, float] = field(default_factory=lambda: dict(PAPER_PV_UM))
    drift_um_per_year: float = DEFAULT_DRIFT_UM_PER_YEAR
    utc_offset_minutes: int = 0
    epoch: str = DEFAULT_EPOCH

    def __post_init__(self) -> None:
        if not isinstance(self.machine_id, str) or not _ID_RE.match(self.machine_id):
            raise ValueError(f"MachineSpec: machine_id {self.machine_id!r} does not match {_ID_RE.pattern}")
        travel = {}
        for a in AXES:
            if a not in self.travel_mm:
                raise ValueError(f"MachineSpec {self.machine_id}: travel_mm lacks axis {a!r}")
            lo, hi = (float(v) for v in self.travel_mm[a])
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ValueError(f"MachineSpec {self.machine_id}: travel of {a} must have lo < hi, got ({lo}, {hi})")
            travel[a] = (lo, hi)
        object.__setattr__(self, "travel_mm", travel)
        if not (math.isfinite(self.noise_um) and self.noise_um > 0):
            raise ValueError(f"MachineSpec {self.machine_id}: noise_um must be > 0, got {self.noise_um!r}")
        pv = {c: float(self.straightness_pv_um[c]) for c in COMPONENTS}
        object.__setattr__(self, "straightness_pv_um", pv)
        effects = tuple(self.effects)
        for e in effects:
            effect_name(e)  # TypeError for anything that is not a simulator effect
        keys = [effect_key(e) for e in effects]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"MachineSpec {self.machine_id}: more than one effect at {dup}; combine them into one")
        object.__setattr__(self, "effects", effects)
        object.__setattr__(self, "seed", int(self.seed))

    def length_mm(self, axis: str) -> float:
        lo, hi = self.travel_mm[axis]
        return hi - lo

    def with_effects(self, effects: Sequence[Effect]) -> "MachineSpec":
        """Same machine (same shapes), other effects."""
        return replace(self, effects=tuple(effects))

    def to_dict(self) -> dict[str, Any]:
        return {
            "machine_id": self.machine_id,
            "travel_mm": {a: list(v) for a, v in self.travel_mm.items()},
            "noise_um": self.noise_um,
            "effects": [effect_to_dict(e) for e in self.effects],
            "seed": self.seed,
            "straightness_pv_um": dict(self.straightness_pv_um),
            "drift_um_per_year": self.drift_um_per_year,
            "utc_offset_minutes": self.utc_offset_minutes,
            "epoch": self.epoch,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "MachineSpec":
        return cls(
            machine_id=d["machine_id"],
            travel_mm={a: tuple(v) for a, v in d["travel_mm"].items()},
            noise_um=float(d["noise_um"]),
            effects=tuple(effect_from_dict(e) for e in d["effects"]),
            seed=int(d["seed"]),
            straightness_pv_um=dict(d["straightness_pv_um"]),
            drift_um_per_year=float(d["drift_um_per_year"]),
            utc_offset_minutes=int(d["utc_offset_minutes"]),
            epoch=d["epoch"],
        )


def scaled_pv_um(travel_mm: Mapping[str, tuple[float, float]], rng: np.random.Generator | None) -> dict[str, float]:
    """P-V straightness per component by the module's magnitude rule; rng None = factor 1."""
    out = {}
    for c in COMPONENTS:
        p = moving_axis(c)
        lo, hi = travel_mm[p]
        plo, phi = PAPER_TRAVEL_MM[p]
        factor = 1.0 if rng is None else float(rng.uniform(*PV_FACTOR_RANGE))
        out[c] = PAPER_PV_UM[c] * ((hi - lo) / (phi - plo)) ** SIZE_EXPONENT * factor
    return out


def random_travel(rng: np.random.Generator) -> dict[str, tuple[float, float]]:
    """Random travel per axis with varied coordinate origins.

    Lengths from ``RANDOM_TRAVEL_LENGTH_MM`` rounded to 10 mm; the origin is one of: 0..L,
    -L..0 (negative travel, common on controls that home at the positive end), -L/2..L/2 (centred)
    or o..o+L with o in 20..500 mm (offset home position).
    """
    out = {}
    for a in AXES:
        length = round(float(rng.uniform(*RANDOM_TRAVEL_LENGTH_MM[a])) / 10.0) * 10.0
        style = int(rng.integers(0, 4))
        if style == 0:
            lo = 0.0
        elif style == 1:
            lo = -length
        elif style == 2:
            lo = -length / 2.0
        else:
            lo = round(float(rng.uniform(20.0, 500.0)), 1)
        out[a] = (lo, lo + length)
    return out


def random_machine(
    machine_id: str,
    rng: np.random.Generator,
    *,
    travel_mm: Mapping[str, tuple[float, float]] | None = None,
    effects: Sequence[Effect] = (),
    noise_um: float | None = None,
    drift_um_per_year: float = DEFAULT_DRIFT_UM_PER_YEAR,
) -> MachineSpec:
    """A random machine: travel (unless given), magnitudes by the scaling rule, noise, seed.

    The draws come from ``rng`` in a fixed order, so the same rng state gives the same machine.
    """
    travel = dict(travel_mm) if travel_mm is not None else random_travel(rng)
    travel = {a: (float(v[0]), float(v[1])) for a, v in travel.items()}
    pv = scaled_pv_um(travel, rng)
    noise = float(rng.uniform(*NOISE_UM_RANGE))
    seed = int(rng.integers(0, 2**63 - 1))
    offset = int(rng.choice(SITE_UTC_OFFSETS_MIN))
    start_day = int(rng.integers(0, 365))
    epoch = (np.datetime64("2026-01-05T07:00:00") + np.timedelta64(start_day, "D")).astype(str) + "+00:00"
    return MachineSpec(
        machine_id=machine_id,
        travel_mm=travel,
        noise_um=noise if noise_um is None else float(noise_um),
        effects=tuple(effects),
        seed=seed,
        straightness_pv_um=pv,
        drift_um_per_year=drift_um_per_year,
        utc_offset_minutes=offset,
        epoch=epoch,
    )


def paper_machine(rng: np.random.Generator, machine_id: str = "PAPER", effects: Sequence[Effect] = ()) -> MachineSpec:
    """The seed paper's gantry machine: travel X 14300, Y 3000, Z 2500 mm from 0, and its P-V
    straightness per component exactly (XZ 200, XY 79, YZ 52, YX 25, ZX 20, ZY 35 µm).

    ``rng`` draws the noise (U(0.5, 1.0) µm) and the shape seed.
    """
    noise = float(rng.uniform(*NOISE_UM_RANGE))
    seed = int(rng.integers(0, 2**63 - 1))
    return MachineSpec(
        machine_id=machine_id,
        travel_mm=dict(PAPER_TRAVEL_MM),
        noise_um=noise,
        effects=tuple(effects),
        seed=seed,
        straightness_pv_um=dict(PAPER_PV_UM),
        utc_offset_minutes=PAPER_SITE_UTC_OFFSET_MIN,
    )
