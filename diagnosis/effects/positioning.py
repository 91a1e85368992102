"""Positioning error of a linear axis: ΔP += e(p) um along P's own direction, component ``"PP"``
(ISO 230-2's E_XX, E_YY, E_ZZ; :class:`diagnosis.terms.PositioningTerm`).

The seed paper's model has straightness only, and a straightness run cannot see a positioning
error: it measures across its axis, and a run of another axis holds P fixed (a constant, taken
by its set-up line). Diagonal runs can: along an ISO 230-6 diagonal with a P part, P moves and
the laser measures along the path, so e(p) u_P is in every point. Every real axis has one unless
its control compensates it (a scale 2-20 um/m from thermal expansion of the scale or the screw,
plus a pitch-error curve). Left out, it bends the shared straightness shapes to fit the
diagonals and is taken by whatever effect the diagonals see (on the other tool's campaigns with
5-15 um/m scales and 5 um bows, Abbe terms of 2-150 urad).

e = line-free shape + scale (its slope), the scale only where the diagonals see it and no Abbe
term with its offset along P carries it as its level (the same column, ΔP += a p). Along the
four body diagonals every axis' scale gives the same slope in the path, so only one sum of the
three scales is seen: the first term takes it, ``scale_seen_only_with`` in its evidence names
the axes it stands for, and a later one carries no scale. Face diagonals separate them. Reported size: max |e| over the span of P the diagonals cover.
"""

from __future__ import annotations

import numpy as np

from ..basis import LineFreeSpline
from ..data import AXES, diagonal_rows
from ..shapes import targets_of_one_run
from ..terms import PositioningTerm
from .base import (Candidate, Context, axis_index, columns_of, shape_candidate,
                   share_apart_from_squareness, visible)

#: Least travel of P along the diagonal rows (mm) for a positioning candidate: over 1 mm a
#: 10 um/m scale is 0.01 um, far below any laser's noise.
MIN_SPAN_MM = 1.0
#: Share of the scale column's information that the current model must leave it for the
#: candidate to carry it. A column that is a combination of the model's keeps ~1e-14 (rounding);
#: any column the runs tell apart keeps orders of magnitude more.
OWN_INFORMATION_REL = 1e-8
#: Least share of the scale's information (given the model) that must remain once the squareness
#: of every plane not yet in the model is given too (as the Abbe tilt's,
#: :data:`.abbe.TILT_OWN_INFORMATION_FRAC`). Four body diagonals see the scales' sum apart from
#: every squareness (share ~1); three see four slopes through three, and a scale there took the
#: place of two squareness angles (40 and 31 urad on a 60 mm Z axis of the odd-plan campaigns).
SCALE_OWN_INFORMATION_FRAC = 0.5
#: Correlation of two axes' projected scale columns above which the runs see only their sum.
#: Exactly collinear columns (body diagonals) give 1 - 1e-15; separable ones far less.
SHARED_SCALE_CORRELATION = 0.999


class PositioningEffect:
    name = "positioning"
    needs = "diagonal runs along which the axis moves, measured along the path or the axis (ISO 230-6)"

    def candidates(self, ctx: Context) -> list[Candidate]:
        out = []
        for a in AXES:
            span = diagonal_span(ctx.meas, a)
            if span is None:
                continue
            lo, hi, n_targets = span
            comp = a + a
            sloped = _sloped(ctx, comp)
            c = shape_candidate("positioning", {"component": comp}, ctx, lo, hi, n_targets,
                                lambda spline, th, comp=comp, sl=sloped: PositioningTerm(comp, spline, th, sl), "um",
                                n_extra=int(sloped), variant_key=(sloped,),
                                evidence={"scale_seen_only_with": _scale_shared_with(ctx, comp)})
            if c is not None:
                out.append(c)
        return out


def diagonal_span(m, a: str) -> tuple[float, float, int] | None:
    """``(lo, hi, targets)`` of axis ``a`` over the diagonal rows that see its positioning error
    (``a`` moves, the measuring direction has an ``a`` part), ``targets`` the most distinct
    positions one of those runs takes (:func:`diagnosis.shapes.targets_of_one_run`: diagonals
    of different lengths interleave their points), or None where they span :data:`MIN_SPAN_MM`
    or less."""
    i = axis_index(a)
    rows = diagonal_rows(m, a, a)
    if not np.any(rows):
        return None
    p = m.pos_mm[rows, i]
    lo, hi = float(p.min()), float(p.max())
    return (lo, hi, targets_of_one_run(m, rows, i)) if hi - lo > MIN_SPAN_MM else None


def _scale_columns(ctx: Context) -> dict:
    """``{comp: (n, 1)}``: each axis' scale column with the runs' nuisance projected out, for the
    axes whose scale some run sees (built once per diagnosis)."""

    def build():
        out = {}
        for a in AXES:
            span = diagonal_span(ctx.meas, a)
            if span is None:
                continue
            spline = LineFreeSpline.uniform(span[0], span[1], 2)
            x = columns_of(PositioningTerm(a + a, spline, np.zeros(spline.k + 1)), ctx)[:, -1:]
            if visible(ctx.meas, x):
                out[a + a] = ctx.meas.project(x)
        return out

    return ctx.memo(("positioning-scale-columns",), build)


def _scale_shared_with(ctx: Context, comp: str) -> list[str]:
    """The other axes' positioning components whose scale column is the same as ``comp``'s on
    the runs (correlation above :data:`SHARED_SCALE_CORRELATION` after the runs' nuisance
    projection): the runs see the scales of those axes only in one sum with this one's (the four
    body diagonals see one sum of all three)."""
    cols = {c: x[:, 0] / np.sqrt(x[:, 0] @ x[:, 0]) for c, x in _scale_columns(ctx).items()}
    if comp not in cols:
        return []
    return sorted(o for o in cols if o != comp and abs(float(cols[comp] @ cols[o])) > SHARED_SCALE_CORRELATION)


def _sloped(ctx: Context, comp: str) -> bool:
    """Whether the candidate of ``comp`` ("PP") carries the scale: its column survives the runs'
    nuisance projection, no accepted Abbe term with offset P on a component onto P carries it as
    its level (:mod:`diagnosis.effects.abbe`), and the current model leaves it information of
    its own (at least :data:`OWN_INFORMATION_REL` of it): along body diagonals only, a second
    axis' scale is exactly the first one's column; and the diagonals determine it apart from
    the squareness of the planes not yet in the model (:data:`SCALE_OWN_INFORMATION_FRAC`)."""
    a = comp[0]
    if any(f"abbe:{o}{a}:{a}" in ctx.accepted for o in AXES if o != a):
        return False
    x = _scale_columns(ctx).get(comp)
    if x is None:
        return False
    own = float(ctx.state.schur(ctx.state.Xp.T @ x, x.T @ x)[0, 0])
    return (own > OWN_INFORMATION_REL * float(x[:, 0] @ x[:, 0])
            and share_apart_from_squareness(ctx, x) >= SCALE_OWN_INFORMATION_FRAC)
