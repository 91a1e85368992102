"""Reversal (backlash-like) error of a component: ΔQ += motion_P * um / 2 (DESIGN).

Forward and reverse passes of a run share its set-up line (contracts §1), so a constant
difference between the passes survives the nuisance projection. The sign follows each row's
measured direction of motion of the moving axis P (the pass's displacement over time), so
diagonal runs see the reversal of every component whose moving axis they move.

Places: the six straightness components, and each axis' positioning component ``"PP"`` (the
drive's lost motion, ISO 230-2's reversal value B: ΔP += motion_P * um / 2) where diagonal runs
move P and measure along it. A straightness run cannot see the latter (it measures across its
axis); the diagonals do, each in proportion to u_P, its path's P part. Along the four body
diagonals u_P has one sign with the motion in every run, so the three axes' lost motions give
one column and only their sum (weighted by u_P) is seen: the selection then takes one and the
other two are its aliases, reported as such and not applied (diagnosis.core._aliases). Face
diagonals of the three planes tell them apart.
"""

from __future__ import annotations

import numpy as np

from ..data import AXES, COMPONENTS, diagonal_rows
from ..terms import ReversalTerm
from .base import Candidate, Context, columns_of, visible


class ReversalEffect:
    name = "reversal"
    needs = "runs measured in both directions of travel (forward and reverse passes)"

    def candidates(self, ctx: Context) -> list[Candidate]:
        return ctx.memo((self.name,), lambda: self._candidates(ctx))

    def _candidates(self, ctx: Context) -> list[Candidate]:
        out = []
        positioning = [a + a for a in AXES if np.any(diagonal_rows(ctx.meas, a, a))]
        for comp in [c for c in COMPONENTS if ctx.shape_of(c) is not None] + positioning:
            X = columns_of(ReversalTerm(comp, [1.0]), ctx)
            if not visible(ctx.meas, X):
                continue

            def summarize(theta, cov):
                return {"um": float(theta[0])}, {"um": float(np.sqrt(max(cov[0, 0], 0.0)))}, {}

            out.append(Candidate("reversal", {"component": comp}, X,
                                 term=lambda th, comp=comp: ReversalTerm(comp, th), summarize=summarize))
        return out
