"""Thermal shape change of a component: ΔQ += (T - 20 °C) g(p), g line-free, um/°C (DESIGN).

Observable when the component's runs are taken at different temperatures: the runs' shapes then
differ by (T_r - T_s) g. The part of g common to all runs at their mean temperature sits in the
straightness shape, which the joint model refits together with g. Reported size: max |g|.
"""

from __future__ import annotations

from ..data import COMPONENTS
from ..terms import ThermalTerm
from .base import Candidate, Context, rows_vary, shape_candidate

#: Temperature spread (°C) below which a component's runs carry no thermal information: 0.1 °C is
#: the resolution of a workshop structure-temperature sensor.
MIN_TEMPERATURE_SPREAD_C = 0.1


class ThermalEffect:
    name = "thermal"
    needs = f"runs of the same component at temperatures at least {MIN_TEMPERATURE_SPREAD_C:g} °C apart (temperature_c)"

    def candidates(self, ctx: Context) -> list[Candidate]:
        m = ctx.meas
        if m.temperature_c is None:
            return []
        out = []
        for comp in COMPONENTS:
            sb = ctx.shape_of(comp)
            if sb is None or not rows_vary(m.temperature_c, sb.rows, MIN_TEMPERATURE_SPREAD_C):
                continue
            c = shape_candidate("thermal", {"component": comp}, ctx, sb.spline.lo, sb.spline.hi, sb.n_targets,
                                lambda spline, th, comp=comp: ThermalTerm(comp, spline, th), "um_per_c")
            if c is not None:
                out.append(c)
        return out
