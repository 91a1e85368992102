"""Abbe error: an angular error ε(p) of the moving axis P times the tool's offset along another
axis R: ΔQ += ε(p)[urad] r[mm] 1e-3 um, ε line-free (DESIGN).

Observable when the component's runs are taken at different positions of R: the runs' shapes
then differ by (r_a - r_b) ε 1e-3. A constant or linear part of ε would act like squareness or a
rigid rotation and is carried there, hence line-free. Offset axes tried: both axes other than P
(the third axis R and the direction axis Q), wherever the component's runs vary in them.
Reported size: max |ε| in urad.
"""

from __future__ import annotations

import numpy as np

from ..data import AXES, COMPONENTS
from ..terms import AbbeTerm
from .base import Candidate, Context, axis_index, rows_vary, shape_candidate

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
                c = shape_candidate(
                    "abbe", {"component": comp, "offset_axis": r}, ctx, sb.spline.lo, sb.spline.hi, sb.n_targets,
                    lambda spline, th, comp=comp, r=r, r_ref=r_ref: AbbeTerm(comp, r, r_ref, spline, th), "urad")
                if c is not None:
                    out.append(c)
        return out
