"""Squareness of a plane (ISO 230-1 §10.3, ISO 230-6 face/body diagonals).

Field: plane PQ, ΔP += α q 1e-3 um (DESIGN). Straightness runs cannot see it (linear along any
single-axis run, absorbed by the set-up line) nor can diagonal runs measured across the path
(direction X/Y/Z: linear along the run). A path diagonal with unit vector u measures
u · Δ = α u_P u_Q s 1e-3 + const, so the two face diagonals of the plane show opposite slopes
±α u_P u_Q and the body diagonals a sum over the three planes; the joint model uses exactly these
projections (the columns are u · dΔ/dα on every row, zero after the nuisance projection where
the effect is invisible).
"""

from __future__ import annotations

import numpy as np

from ..data import PLANES
from ..terms import SquarenessTerm
from .base import Candidate, Context, columns_of, visible


class SquarenessEffect:
    name = "squareness"
    needs = "diagonal runs across the plane (ISO 230-6 face or body diagonals)"

    def candidates(self, ctx: Context) -> list[Candidate]:
        return ctx.memo((self.name,), lambda: self._candidates(ctx))

    def _candidates(self, ctx: Context) -> list[Candidate]:
        out = []
        for plane in PLANES:
            term0 = SquarenessTerm(plane, [1.0])
            X = columns_of(term0, ctx)
            if not visible(ctx.meas, X):
                continue

            def summarize(theta, cov):
                return {"urad": float(theta[0])}, {"urad": float(np.sqrt(max(cov[0, 0], 0.0)))}, {}

            out.append(Candidate("squareness", {"plane": plane}, X,
                                 term=lambda th, plane=plane: SquarenessTerm(plane, th),
                                 summarize=summarize))
        return out
