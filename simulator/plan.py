"""Campaign plans: which runs a calibration campaign measures, where, and how.

A :class:`RunPlan` is one instrument set-up: a straight path from ``start_mm`` to ``end_mm`` with
targets at given fractions of the path, measured forward then (if bidirectional) reverse at the
same targets. Straightness runs move one axis; diagonal runs two or three. Tests build custom plans
from :func:`straightness_run` / :func:`diagonal_run`; :func:`default_plan` is the full campaign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Mapping, Sequence

import numpy as np

from .effects import AXES, COMPONENTS, direction_axis, moving_axis, third_axis

#: Nominal spacing of straightness targets, mm, and the bounds on their number per axis: e.g. the
#: paper's X (14 300 mm) gets 58 targets at ~250 mm; short axes get at least 25 (closer spacing).
NOMINAL_SPACING_MM = 250.0
TARGETS_PER_AXIS = (25, 60)
#: ISO 230-2 uneven spacing: each interior target moves by U(-j, j) * spacing, j = 0.3, so that
#: periodic errors do not alias (targets stay ordered since 2 * 0.3 < 1).
SPACING_JITTER = 0.3
#: Seed paper, section 3: XY diagonal straightness measured with a 240 mm slide.
PAPER_DIAGONAL_SPACING_MM = 240.0
#: Fractions of the travel at which the fixed axes are placed (near both ends and the middle):
#: three positions of the third axis make abbe/thermal/load shape changes observable.
FIXED_FRACTIONS = (0.1, 0.5, 0.9)
#: The paper's cutting test machined a 13 000 mm guide surface on the 14 300 mm X axis: cutting
#: runs cover the middle 13000/14300 = 91 % of the travel.
CUTTING_COVER_FRAC = 13000.0 / 14300.0
#: Campaign temperatures, °C: the reference 20 °C plus a cool and a warm repeat (shop spread).
PLAN_TEMPERATURES_C = (20.0, 18.0, 23.0)
#: Each run's actual mean temperature scatters around its nominal by this sigma, °C.
RUN_TEMPERATURE_SIGMA_C = 0.3
#: Components measured under ``cutting`` (machined surface), as in the paper: the X components.
DEFAULT_CUTTING_COMPONENTS = ("XY", "XZ")

INSTRUMENT_LASER = "laser interferometer, straightness optics"
INSTRUMENT_DIAGONAL = "laser interferometer, linear optics along diagonal (ISO 230-6)"
INSTRUMENT_SURFACE = "probe on machined surface, 240 mm slide"
INSTRUMENT_CUT = "probe on machined guide surface"


@dataclass(frozen=True)
class RunPlan:
    """One run (instrument set-up) of a campaign.

    run_id : unique within the machine. test : 'straightness' | 'diagonal'.
    axis : moving axis ('X', 'Y', 'Z') or axes ('XY', 'YZ', 'ZX', 'XYZ').
    direction : deviation direction 'X' | 'Y' | 'Z', or 'path' (diagonal only).
    start_mm, end_mm : (x, y, z) of the first and last target of the forward pass, mm.
    n_targets : number of targets (used when ``targets`` is None).
    targets : increasing fractions of the path in [0, 1] (ISO 230-2 uneven spacing); None = the
        measurement draws them (uniform spacing with ``SPACING_JITTER``, ends included).
    temperature_c : mean structure temperature of the run, °C. condition : 'no_load' | 'cutting'.
    bidirectional : forward pass then reverse pass at the same targets.
    """

    run_id: str
    test: str
    axis: str
    direction: str
    start_mm: tuple[float, float, float]
    end_mm: tuple[float, float, float]
    n_targets: int
    targets: tuple[float, ...] | None = None
    temperature_c: float = 20.0
    condition: str = "no_load"
    bidirectional: bool = True
    instrument: str = INSTRUMENT_LASER

    def __post_init__(self) -> None:
        start = tuple(float(v) for v in self.start_mm)
        end = tuple(float(v) for v in self.end_mm)
        object.__setattr__(self, "start_mm", start)
        object.__setattr__(self, "end_mm", end)
        moving = "".join(a for a, s, e in zip(AXES, start, end) if s != e)
        where = f"RunPlan {self.run_id!r}"
        if self.test == "straightness":
            if self.axis not in AXES or moving != self.axis:
                raise ValueError(f"{where}: straightness axis {self.axis!r} but axes moving {moving!r}")
            if self.direction not in AXES or self.direction == self.axis:
                raise ValueError(f"{where}: straightness direction must be another axis, got {self.direction!r}")
        elif self.test == "diagonal":
            if self.axis not in ("XY", "YZ", "ZX", "XYZ") or set(moving) != set(self.axis):
                raise ValueError(f"{where}: diagonal axis {self.axis!r} but axes moving {moving!r}")
            if self.direction not in ("X", "Y", "Z", "path"):
                raise ValueError(f"{where}: bad direction {self.direction!r}")
        else:
            raise ValueError(f"{where}: test must be 'straightness' or 'diagonal', got {self.test!r}")
        if self.condition not in ("no_load", "cutting"):
            raise ValueError(f"{where}: condition must be 'no_load' or 'cutting', got {self.condition!r}")
        if self.targets is not None:
            t = np.asarray(self.targets, dtype=float)
            if t.ndim != 1 or t.size < 5 or np.any(np.diff(t) <= 0) or t[0] < 0 or t[-1] > 1:
                raise ValueError(f"{where}: targets must be >= 5 increasing fractions in [0, 1]")
            object.__setattr__(self, "targets", tuple(float(v) for v in t))
            object.__setattr__(self, "n_targets", int(t.size))
        elif self.n_targets < 5:
            raise ValueError(f"{where}: n_targets must be >= 5 (ISO 230-2), got {self.n_targets}")

    @property
    def length_mm(self) -> float:
        return math.dist(self.start_mm, self.end_mm)

    @property
    def component(self) -> str | None:
        """Straightness component measured ('XY', ...), None for diagonal runs."""
        return self.axis + self.direction if self.test == "straightness" else None


@dataclass(frozen=True)
class Plan:
    """A campaign: its runs in measurement order, starting at ``start_at`` (aware datetime).

    t_days : days since the machine's epoch (drift is evaluated at this time for the campaign).
    new_day_before : run ids that start at the next morning's shift (e.g. a block of runs at
        another shop temperature: a structure does not change by degrees within hours).
    """

    machine_id: str
    campaign: int
    t_days: float
    start_at: datetime
    runs: tuple[RunPlan, ...] = field(default_factory=tuple)
    new_day_before: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        object.__setattr__(self, "runs", tuple(self.runs))
        object.__setattr__(self, "new_day_before", frozenset(self.new_day_before))
        ids = [r.run_id for r in self.runs]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"Plan {self.machine_id} campaign {self.campaign}: duplicate run ids {dup}")
        if self.start_at.tzinfo is None:
            raise ValueError("Plan.start_at must be timezone-aware")


def n_targets_for(length_mm: float, spacing_mm: float = NOMINAL_SPACING_MM) -> int:
    """Targets for a path: about one per ``spacing_mm``, clipped to ``TARGETS_PER_AXIS``."""
    return int(np.clip(round(length_mm / spacing_mm) + 1, *TARGETS_PER_AXIS))


def iso_targets(n: int, rng: np.random.Generator, jitter: float = SPACING_JITTER) -> tuple[float, ...]:
    """n increasing fractions in [0, 1], both ends included, interior ones offset by
    U(-jitter, jitter) of the nominal spacing (ISO 230-2 uneven spacing)."""
    t = np.linspace(0.0, 1.0, n)
    t[1:-1] += rng.uniform(-jitter, jitter, size=n - 2) / (n - 1)
    return tuple(float(v) for v in t)


def _at(travel: Mapping[str, tuple[float, float]], axis: str, frac: float) -> float:
    lo, hi = travel[axis]
    return round(lo + frac * (hi - lo), 3)


def straightness_run(
    spec,
    component: str,
    run_id: str,
    *,
    fixed_mm: Mapping[str, float] | None = None,
    span_frac: tuple[float, float] = (0.0, 1.0),
    n_targets: int | None = None,
    targets: Sequence[float] | None = None,
    temperature_c: float = 20.0,
    condition: str = "no_load",
    bidirectional: bool = True,
    instrument: str | None = None,
) -> RunPlan:
    """A straightness run of ``component`` (e.g. 'XZ') over ``span_frac`` of the moving axis's
    travel (forward pass toward +), fixed axes at ``fixed_mm`` (default: mid-travel)."""
    if component not in COMPONENTS:
        raise ValueError(f"unknown component {component!r}")
    p = moving_axis(component)
    fixed = {a: _at(spec.travel_mm, a, 0.5) for a in AXES if a != p}
    fixed.update(fixed_mm or {})
    start = [fixed.get(a, 0.0) for a in AXES]
    end = list(start)
    i = AXES.index(p)
    start[i] = _at(spec.travel_mm, p, span_frac[0])
    end[i] = _at(spec.travel_mm, p, span_frac[1])
    n = n_targets or n_targets_for(end[i] - start[i])
    if instrument is None:
        instrument = INSTRUMENT_CUT if condition == "cutting" else INSTRUMENT_LASER
    return RunPlan(
        run_id, "straightness", p, direction_axis(component), tuple(start), tuple(end), n,
        tuple(targets) if targets is not None else None, temperature_c, condition, bidirectional,
        instrument,
    )


def diagonal_run(
    spec,
    axes: str,
    run_id: str,
    *,
    start_corner: Mapping[str, str] | None = None,
    direction: str = "path",
    fixed_mm: Mapping[str, float] | None = None,
    n_targets: int | None = None,
    targets: Sequence[float] | None = None,
    temperature_c: float = 20.0,
    condition: str = "no_load",
    bidirectional: bool = True,
    instrument: str | None = None,
) -> RunPlan:
    """A face ('XY', 'YZ', 'ZX') or body ('XYZ') diagonal from one corner to the opposite one.

    start_corner : moving axis -> 'lo' | 'hi' (default all 'lo'); the end is the opposite corner.
    fixed_mm : position of the non-moving axis (face diagonals; default mid-travel).
    """
    if axes not in ("XY", "YZ", "ZX", "XYZ"):
        raise ValueError(f"diagonal axes must be XY, YZ, ZX or XYZ, got {axes!r}")
    corner = {a: "lo" for a in axes}
    corner.update(start_corner or {})
    start, end = [], []
    for a in AXES:
        lo, hi = spec.travel_mm[a]
        if a in axes:
            s, e = (lo, hi) if corner[a] == "lo" else (hi, lo)
        else:
            s = e = (fixed_mm or {}).get(a, _at(spec.travel_mm, a, 0.5))
        start.append(s)
        end.append(e)
    n = n_targets or n_targets_for(math.dist(start, end))
    if instrument is None:
        instrument = INSTRUMENT_DIAGONAL if direction == "path" else INSTRUMENT_LASER
    return RunPlan(
        run_id, "diagonal", axes, direction, tuple(start), tuple(end), n,
        tuple(targets) if targets is not None else None, temperature_c, condition, bidirectional,
        instrument,
    )


def default_plan(
    spec,
    campaign: int = 1,
    t_days: float = 0.0,
    rng: np.random.Generator | None = None,
    *,
    cutting_components: Sequence[str] = DEFAULT_CUTTING_COMPONENTS,
    temperatures_c: Sequence[float] = PLAN_TEMPERATURES_C,
    start_at: datetime | None = None,
    targets_per_axis: int | None = None,
) -> Plan:
    """The full calibration campaign of a machine (about 70 runs, 4 000-6 000 points).

    ``targets_per_axis``: straightness targets of every axis (None: about one per
    :data:`NOMINAL_SPACING_MM` within :data:`TARGETS_PER_AXIS`); e.g. 1 000 for a dense campaign.

    Per component PQ (third axis R), all bidirectional, targets shared per axis (ISO 230-2 uneven):
      - at ``temperatures_c[0]``: R at 10/50/90 % of travel (Q mid); Q at 10/90 % (R mid); a repeat
        at (Q mid, R mid)  -> 6 runs;
      - one run at (Q mid, R mid) for each further temperature (default 18 and 23 °C);
      - for ``cutting_components`` (default the X components, as in the paper): two ``cutting``
        runs over the middle 91 % of the travel at (Q mid, R mid).
    Diagonals: each face diagonal both ways ('path', other axis mid), the four body diagonals
    ('path'), and the paper's validation: the XY diagonal (lo, lo) -> (hi, hi) at Z mid with 240 mm
    point spacing, measured in X, Y and Z on the machined surface (``cutting``).
    Each further-temperature block starts on a new day (``Plan.new_day_before``).
    Run ids: ``C{campaign}-{component}-{nn}`` and ``C{campaign}-D{axes}-{direction}-{nn}``.
    """
    rng = rng if rng is not None else np.random.default_rng([spec.seed, 99, campaign])
    if start_at is None:
        epoch = datetime.fromisoformat(spec.epoch)
        start_at = epoch + timedelta(days=float(t_days))
    pre = f"C{campaign}"
    t_ref, *t_other = list(temperatures_c)

    def temp(nominal: float) -> float:
        return round(nominal + float(rng.normal(0.0, RUN_TEMPERATURE_SIGMA_C)), 2)

    def n_targets(length_mm: float) -> int:
        return n_targets_for(length_mm) if targets_per_axis is None else int(targets_per_axis)

    axis_targets = {a: iso_targets(n_targets(spec.length_mm(a)), rng) for a in AXES}
    cut_targets = {a: iso_targets(n_targets(spec.length_mm(a) * CUTTING_COVER_FRAC), rng) for a in AXES}
    edge = (1.0 - CUTTING_COVER_FRAC) / 2.0
    ref_runs, other_runs, cut_runs = [], [], []
    for c in COMPONENTS:
        p, q, r = moving_axis(c), direction_axis(c), third_axis(c)
        counter = iter(range(1, 100))

        def rid() -> str:
            return f"{pre}-{c}-{next(counter):02d}"

        mid = {q: _at(spec.travel_mm, q, 0.5), r: _at(spec.travel_mm, r, 0.5)}
        for f in FIXED_FRACTIONS:
            ref_runs.append(straightness_run(spec, c, rid(), fixed_mm={**mid, r: _at(spec.travel_mm, r, f)},
                                             targets=axis_targets[p], temperature_c=temp(t_ref)))
        for f in (FIXED_FRACTIONS[0], FIXED_FRACTIONS[-1]):
            ref_runs.append(straightness_run(spec, c, rid(), fixed_mm={**mid, q: _at(spec.travel_mm, q, f)},
                                             targets=axis_targets[p], temperature_c=temp(t_ref)))
        ref_runs.append(straightness_run(spec, c, rid(), fixed_mm=mid, targets=axis_targets[p],
                                         temperature_c=temp(t_ref)))
        for t_nom in t_other:
            other_runs.append((t_nom, straightness_run(spec, c, rid(), fixed_mm=mid, targets=axis_targets[p],
                                                       temperature_c=temp(t_nom))))
        if c in cutting_components:
            for _ in range(2):
                cut_runs.append(straightness_run(
                    spec, c, rid(), fixed_mm=mid, span_frac=(edge, 1.0 - edge), targets=cut_targets[p],
                    temperature_c=temp(t_ref), condition="cutting"))
    diag_runs = []
    for axes in ("XY", "YZ", "ZX"):
        k = iter(range(1, 100))
        for corner in ({axes[0]: "lo", axes[1]: "lo"}, {axes[0]: "hi", axes[1]: "lo"}):
            diag_runs.append(diagonal_run(spec, axes, f"{pre}-D{axes}-path-{next(k):02d}", start_corner=corner,
                                          temperature_c=temp(t_ref)))
    k = iter(range(1, 100))
    for corner in ({}, {"X": "hi"}, {"Y": "hi"}, {"Z": "hi"}):
        diag_runs.append(diagonal_run(spec, "XYZ", f"{pre}-DXYZ-path-{next(k):02d}", start_corner=corner,
                                      temperature_c=temp(t_ref)))
    d_len = math.hypot(spec.length_mm("X"), spec.length_mm("Y"))
    slide = np.arange(0.0, d_len + 1e-9, PAPER_DIAGONAL_SPACING_MM) / d_len
    for direction in AXES:
        diag_runs.append(diagonal_run(
            spec, "XY", f"{pre}-DXY-{direction}-01", direction=direction, targets=tuple(slide),
            temperature_c=temp(t_ref), condition="cutting", instrument=INSTRUMENT_SURFACE))
    # Order: reference-temperature block, cutting, diagonals, then the cool / warm repeats.
    others_sorted = sorted(other_runs, key=lambda tr: t_other.index(tr[0]))
    breaks = {r.run_id for i, (t, r) in enumerate(others_sorted) if i == 0 or others_sorted[i - 1][0] != t}
    runs = ref_runs + cut_runs + diag_runs + [r for _, r in others_sorted]
    return Plan(spec.machine_id, campaign, float(t_days), start_at, tuple(runs), frozenset(breaks))
