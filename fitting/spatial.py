"""The spatial error model: superposition of the straightness components (contracts §2).

    dx = f_YX(y) + f_ZX(z),   dy = f_XY(x) + f_ZY(z),   dz = f_XZ(x) + f_YZ(y)      (um)

(seed paper §1.2, eq. 3), plus optional additive *terms* (effects found by the closed-loop
diagnosis: squareness, thermal, ...). A term is any object with
``predict(x_mm, y_mm, z_mm, state: dict) -> (dx_um, dy_um, dz_um)`` and ``to_dict() -> dict``,
whose class is registered under a name in :data:`TERMS` (``@register_term("name")``, class method
``from_dict(d)``); ``to_dict`` of the model stores ``{"term": name, **term.to_dict()}``.
No effect terms are implemented here.

Outside a component's measured travel the model never extrapolates: ``outside='hold'`` holds
the component's value at the nearest end of its travel (the compensation stays at its last
measured value, which is what a controller table does), ``outside='raise'`` refuses with a
ValueError naming the axis, the first offending value and the travel.

Evaluation merges the two components of each moving axis on common pieces (derived once and
cached, never serialised), so each point's piece is located once per axis
(:mod:`fitting._axis_eval`).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ._axis_eval import CHUNK, AxisEvaluator, make_buffers
from .component import COMPONENTS, ComponentFit

__all__ = ["SpatialModel", "TERMS", "register_term", "AXIS_INDEX", "travel_by_axis_mm"]

AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

#: name -> term class with ``from_dict``; open registry for the diagnosis' effect terms.
TERMS: dict[str, type] = {}


def travel_by_axis_mm(components: Mapping[str, ComponentFit], common: bool = False) -> dict[str, tuple[float, float]]:
    """Per moving axis, the measured travel of its components (mm): their union, or with
    ``common`` their intersection, the span over which none of them holds an end value (module
    docstring). Axes without a component are absent."""
    out: dict[str, tuple[float, float]] = {}
    pick = (max, min) if common else (min, max)
    for name, comp in components.items():
        lo, hi = (float(v) for v in comp.travel_mm)
        a = name[0]
        out[a] = (pick[0](lo, out[a][0]), pick[1](hi, out[a][1])) if a in out else (lo, hi)
    return out


def register_term(name: str):
    """Class decorator registering an effect term class under ``name``."""

    def deco(cls):
        TERMS[name] = cls
        cls.term_name = name
        return cls

    return deco


class SpatialModel:
    """Volumetric straightness model of one machine.

    Parameters
    ----------
    components : Mapping[str, ComponentFit]
        Fitted components by name (subset of ``XY XZ YX YZ ZX ZY``); missing ones contribute 0
        and are listed in :attr:`missing`.
    outside : {'hold', 'raise'}
        Behaviour outside a component's measured travel (module docstring).
    terms : sequence, optional
        Additive effect terms (module docstring).
    """

    def __init__(self, components: Mapping[str, ComponentFit], outside: str = "hold", terms=()):
        if outside not in ("hold", "raise"):
            raise ValueError(f"outside must be 'hold' or 'raise', got {outside!r}")
        unknown = sorted(set(components) - set(COMPONENTS))
        if unknown:
            raise ValueError(f"unknown component names {unknown}; expected a subset of {list(COMPONENTS)}")
        self.components = {k: components[k] for k in COMPONENTS if k in components}
        self.outside = outside
        self.terms = list(terms)
        for t in self.terms:
            if not hasattr(t, "predict"):
                raise TypeError(f"term {t!r} has no predict(x, y, z, state)")

    def _axis_evaluators(self) -> list:
        """[(moving-axis index, AxisEvaluator)] in X, Y, Z order, built once and cached.

        The cache is keyed on the component names and the identity of the component and shape
        objects, so replacing a component (``model.components[k] = ...``) rebuilds it; it is
        never serialised.
        """
        key = [(name, c, c.shape) for name, c in self.components.items()]
        cache = getattr(self, "_axes_cache", None)
        if cache is None or len(cache[0]) != len(key) or any(
            n0 != n1 or c0 is not c1 or s0 is not s1 for (n0, c0, s0), (n1, c1, s1) in zip(cache[0], key)
        ):
            axes = []
            for axis, ai in AXIS_INDEX.items():
                shapes = [(AXIS_INDEX[n[1]], c.shape) for n, c in self.components.items() if n[0] == axis]
                if shapes:
                    axes.append((ai, AxisEvaluator(shapes)))
            cache = self._axes_cache = (key, axes)
        return cache[1]

    def _check_travel(self, pos) -> None:
        """outside='raise': ValueError for the first component (in COMPONENTS order) with a
        position outside its measured travel, naming the first such point."""
        for name, comp in self.components.items():
            p = pos[AXIS_INDEX[name[0]]]
            lo, hi = comp.travel_mm
            if p.size == 0 or (p.min() >= lo and p.max() <= hi):  # fast path; NaN falls through
                continue
            bad = np.flatnonzero((p < lo) | (p > hi))
            if bad.size:
                raise ValueError(
                    f"{name[0]} = {p[bad[0]]:g} mm (point {int(bad[0])}) is outside the measured "
                    f"travel [{lo:g}, {hi:g}] mm of component {name}"
                )

    def _predict_components(self, pos) -> list:
        """Sum of the fitted components at positions ``pos = (x, y, z)`` ((n,) mm each), as
        [dx, dy, dz] (n,) um; beyond a component's domain its end value is held.

        Equal (to rounding, ~1e-13 um) to ``sum comp.shape(p)`` per direction, summed in
        COMPONENTS order, but one piece lookup per moving axis (fitting._axis_eval), in
        cache-sized chunks.
        """
        n = pos[0].size
        axes = self._axis_evaluators()
        covered = {d for _, ev in axes for d in ev.directions}
        out = [np.empty(n) if d in covered else np.zeros(n) for d in range(3)]
        buf = make_buffers(min(n, CHUNK))
        for s in range(0, n, CHUNK):
            views = [o[s:s + CHUNK] for o in out]
            started = [False, False, False]  # X, Y, Z order keeps the original summation order
            for ai, ev in axes:
                ev.add_into(pos[ai][s:s + CHUNK], views, started, buf)
        return out

    def __getstate__(self):  # pickling: the merged evaluators are derived data, not state
        return {k: v for k, v in self.__dict__.items() if k != "_axes_cache"}

    @property
    def missing(self) -> list[str]:
        """Components without a fit (they contribute 0)."""
        return [k for k in COMPONENTS if k not in self.components]

    def predict(self, x_mm, y_mm, z_mm, *, temperature_c=None, condition=None, travel=None, **state):
        """Predicted error (actual minus commanded) at tool points, um.

        Parameters
        ----------
        x_mm, y_mm, z_mm : array_like, broadcastable to (n,)
            Commanded positions, mm.
        temperature_c, condition, travel : optional
            Machine state, passed to the effect terms in ``state`` (contracts §3 defaults are the
            caller's: 20 °C, ``no_load``, mean of forward and reverse).

        Returns
        -------
        (dx_um, dy_um, dz_um) : three (n,) float arrays
        """
        x, y, z = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in (x_mm, y_mm, z_mm)))
        x, y, z = (v.ravel() for v in (x, y, z))
        pos = (x, y, z)
        if self.outside == "raise":
            self._check_travel(pos)
        out = self._predict_components(pos)
        if self.terms:
            st = {"temperature_c": temperature_c, "condition": condition, "travel": travel, **state}
            for t in self.terms:
                d = t.predict(x, y, z, st)
                for j in range(3):
                    out[j] = out[j] + np.asarray(d[j], dtype=float)
        return out[0], out[1], out[2]

    def to_dict(self) -> dict:
        """JSON-serialisable dict; :meth:`from_dict` restores it exactly."""
        terms = []
        for t in self.terms:
            name = getattr(t, "term_name", None)
            if name is None or TERMS.get(name) is not type(t):
                raise ValueError(f"term {t!r} is not registered (use @register_term)")
            terms.append({"term": name, **t.to_dict()})
        return {
            "kind": "straightness_superposition",
            "outside": self.outside,
            "components": {k: c.to_dict() for k, c in self.components.items()},
            "terms": terms,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "SpatialModel":
        terms = []
        for td in d.get("terms", []):
            name = td["term"]
            if name not in TERMS:
                raise ValueError(f"unknown model term {name!r}; registered: {sorted(TERMS)}")
            terms.append(TERMS[name].from_dict({k: v for k, v in td.items() if k != "term"}))
        comps = {k: ComponentFit.from_dict(v) for k, v in d["components"].items()}
        return cls(comps, outside=d.get("outside", "hold"), terms=terms)

    def with_outside(self, outside: str) -> "SpatialModel":
        """The same model with another out-of-travel behaviour."""
        return SpatialModel(self.components, outside=outside, terms=self.terms)

    def __repr__(self) -> str:
        return (f"SpatialModel(components={list(self.components)}, missing={self.missing}, "
                f"outside={self.outside!r}, terms={len(self.terms)})")
