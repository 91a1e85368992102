"""Shape change under load: ΔQ += h(p) when condition = cutting, h line-free, um (DESIGN).

Observable when some of the component's runs are measured under ``cutting`` (a machined
surface, as in the seed paper) and others not. h is only seen where cutting rows exist, so its
basis spans the moving-axis range of the component's cutting rows (held outside). Reported
size: max |h| over that range.
"""

from __future__ import annotations

import numpy as np

from ..data import COMPONENTS
from ..shapes import distinct_positions
from ..terms import LoadTerm
from .base import Candidate, Context, axis_index, shape_candidate


class LoadEffect:
    name = "load"
    needs = "runs under condition = cutting beside no-load runs of the same component"

    def candidates(self, ctx: Context) -> list[Candidate]:
        m = ctx.meas
        if not np.any(m.cutting):
            return []
        out = []
        for comp in COMPONENTS:
            sb = ctx.shape_of(comp)
            if sb is None:
                continue
            cut = sb.rows & m.cutting
            if not np.any(cut) or np.all(m.cutting[sb.rows]):
                continue
            p = m.pos_mm[cut, axis_index(comp[0])]
            n_t = distinct_positions(p).size
            lo, hi = float(p.min()), float(p.max())
            c = shape_candidate("load", {"component": comp}, ctx, lo, hi, n_t,
                                lambda spline, th, comp=comp: LoadTerm(comp, spline, th), "um")
            if c is not None:
                out.append(c)
        return out
