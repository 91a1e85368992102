"""Reversal (backlash-like) error of a component: ΔQ += motion_P * um / 2 (DESIGN).

Forward and reverse passes of a run share its set-up line (contracts §1), so a constant
difference between the passes survives the nuisance projection. The sign follows each row's
measured direction of motion of the moving axis P (the pass's displacement over time), so
diagonal runs see the reversal of every component whose moving axis they move.
"""

from __future__ import annotations

import numpy as np

from ..data import COMPONENTS
from ..terms import ReversalTerm
from .base import Candidate, Context, columns_of, visible


class ReversalEffect:
    name = "reversal"
    needs = "runs measured in both directions of travel (forward and reverse passes)"

    def candidates(self, ctx: Context) -> list[Candidate]:
        return ctx.memo((self.name,), lambda: self._candidates(ctx))

    def _candidates(self, ctx: Context) -> list[Candidate]:
        out = []
        for comp in COMPONENTS:
            if ctx.shape_of(comp) is None:
                continue
            X = columns_of(ReversalTerm(comp, [1.0]), ctx)
            if not visible(ctx.meas, X):
                continue

            def summarize(theta, cov):
                return {"um": float(theta[0])}, {"um": float(np.sqrt(max(cov[0, 0], 0.0)))}, {}

            out.append(Candidate("reversal", {"component": comp}, X,
                                 term=lambda th, comp=comp: ReversalTerm(comp, th), summarize=summarize))
        return out
