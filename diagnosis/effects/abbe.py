"""Abbe error: an angular error ε(p) of the moving axis P times the tool's offset along another
axis R: ΔQ += ε(p)[urad] r[mm] 1e-3 um (DESIGN, :class:`diagnosis.terms.AbbeTerm`).

Observable when the component's runs are taken at different positions of R: the runs' shapes
then differ by (r_a - r_b) ε 1e-3. ε is a line-free shape plus a tilt (its slope): a bowed
guideway tilts its carriage in proportion to the travel, and the tilt makes ΔQ bilinear in
(p, r), which only diagonal runs see. The tilt is in the candidate where the diagonals see it
and the twin place (component RQ with offset P: the same p r term of ΔQ) has not taken it. A
constant part of ε acts like a squareness of plane QR and is carried there. Offset axes tried:
both axes other than P (the third axis R and the direction axis Q), wherever the component's
runs vary in them. Reported size: max |ε| in urad.
"""

from __future__ import annotations

import numpy as np

from ..data import AXES, COMPONENTS
from ..terms import AbbeTerm
from .base import Candidate, Context, axis_index, columns_of, rows_vary, shape_candidate, visible

#: Offset spread (mm) below which a component's runs carry no Abbe information: 1 mm times a
#: 10 urad angular error is 0.01 um, far below any straightness noise.
MIN_OFFSET_SPREAD_MM = 1.0


class AbbeEffect:
    name = "abbe"
    needs = f"runs of the same component at positions of another axis at least {MIN_OFFSET_SPREAD_MM:g} mm apart"

    def candidates(self, ctx: Context) -> list[Candidate]:
        m = ctx.meas
        out = []
        for comp in COMPONENTS:
            sb = ctx.shape_of(comp)
            if sb is None:
                continue
            for r in AXES:
                if r == comp[0]:
                    continue
                rpos = m.pos_mm[:, axis_index(r)]
                if not rows_vary(rpos, sb.rows, MIN_OFFSET_SPREAD_MM):
                    continue
                r_ref = float(np.mean(rpos[sb.rows]))
                tilted = _tilt_testable(ctx, comp, r, r_ref, sb.spline)
                c = shape_candidate(
                    "abbe", {"component": comp, "offset_axis": r}, ctx, sb.spline.lo, sb.spline.hi, sb.n_targets,
                    lambda spline, th, comp=comp, r=r, r_ref=r_ref, t=tilted: AbbeTerm(comp, r, r_ref, spline, th, t),
                    "urad", n_extra=int(tilted), variant_key=(tilted,))
                if c is not None:
                    out.append(c)
        return out


def _tilt_testable(ctx: Context, comp: str, r: str, r_ref: float, spline) -> bool:
    """Whether the candidate at (comp, offset r) carries the tilt of ε: its column survives the
    runs' nuisance projection (some diagonal sees it), and the twin place (component R Q,
    offset P), whose tilt is the same p r term of ΔQ, has not been accepted (it carries the
    tilt then: the visibility of the two is the same)."""
    if f"abbe:{r}{comp[1]}:{comp[0]}" in ctx.accepted:
        return False

    def build():
        term = AbbeTerm(comp, r, r_ref, spline, np.zeros(spline.k + 1), tilted=True)
        return visible(ctx.meas, columns_of(term, ctx)[:, -1:])

    return bool(ctx.memo(("abbe-tilt", comp, r), build))
