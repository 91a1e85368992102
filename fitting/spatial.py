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
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .component import COMPONENTS, ComponentFit

__all__ = ["SpatialModel", "TERMS", "register_term", "AXIS_INDEX"]

AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

#: name -> term class with ``from_dict``; open registry for the diagnosis' effect terms.
TERMS: dict[str, type] = {}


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
        out = [np.zeros(x.size), np.zeros(x.size), np.zeros(x.size)]
        for name, comp in self.components.items():
            p = pos[AXIS_INDEX[name[0]]]
            if self.outside == "raise":
                lo, hi = comp.travel_mm
                bad = np.flatnonzero((p < lo) | (p > hi))
                if bad.size:
                    raise ValueError(
                        f"{name[0]} = {p[bad[0]]:g} mm (point {int(bad[0])}) is outside the measured "
                        f"travel [{lo:g}, {hi:g}] mm of component {name}"
                    )
            out[AXIS_INDEX[name[1]]] += comp.shape(p)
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
