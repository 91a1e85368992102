"""Model terms of the effects the diagnosis finds, for :class:`fitting.SpatialModel` (``terms=``).

Every term is linear in its parameters ``theta``: :meth:`basis` returns the field's derivative
``dΔ/dθ`` at the points, shape (n, 3, k) (axis order x, y, z), and ``predict`` is
``basis @ theta``. The diagnosis builds its design columns from the same :meth:`basis`
(``u · dΔ/dθ``), so what is fitted and what is predicted are one formula. Conventions are
docs/DESIGN.md's (signs and units restated in each class).

State (the ``state`` dict of ``SpatialModel.predict``): ``temperature_c`` scalar or (n,) (None:
the 20 °C reference), ``condition`` 'no_load' | 'cutting' scalar or (n,) (None: no_load),
``travel`` 'forward' | 'reverse' scalar or (n,) (None, or a None entry: mean of both passes). 'forward' means
every axis moving toward + (the simulator's and the straightness runs' convention); the
diagnosis itself uses each row's measured direction of motion per axis (``motion``).
"""

from __future__ import annotations

import numpy as np

from fitting import register_term

from .basis import LineFreeSpline
from .data import AXES, REFERENCE_TEMPERATURE_C

__all__ = ["SquarenessTerm", "ThermalTerm", "ReversalTerm", "PeriodicTerm", "LoadTerm", "AbbeTerm", "PositioningTerm",
           "prepare_state", "UM_PER_URAD_MM"]

#: 1 urad x 1 mm = 1e-3 um (DESIGN conventions).
UM_PER_URAD_MM = 1e-3


def _bcast(v, n, dtype=float):
    a = np.asarray(v, dtype=dtype)
    if a.ndim == 0:
        return np.full(n, a.item(), dtype=dtype)
    a = a.ravel()
    if a.size != n:
        raise ValueError(f"state array has {a.size} entries, expected {n}")
    return a


def prepare_state(n: int, state: dict | None) -> dict:
    """Normalise a predict() state to arrays: temperature_c (n,), cutting (n,) bool, motion (n, 3)."""
    state = state or {}
    t = state.get("temperature_c")
    temp = np.full(n, REFERENCE_TEMPERATURE_C) if t is None else _bcast(t, n)
    temp = np.where(np.isfinite(temp), temp, REFERENCE_TEMPERATURE_C)
    if "cutting" in state:
        cutting = _bcast(state["cutting"], n, bool)
    else:
        c = state.get("condition")
        if c is None:
            cutting = np.zeros(n, dtype=bool)
        else:
            c = _bcast(c, n, object).astype(str)
            bad = ~np.isin(c, ("no_load", "cutting"))
            if bad.any():
                raise ValueError(f"condition must be 'no_load' or 'cutting', got {c[bad][0]!r}")
            cutting = c == "cutting"
    if "motion" in state:
        motion = np.asarray(state["motion"], dtype=float).reshape(n, 3)
    else:
        tr = state.get("travel")
        if tr is None:
            motion = np.zeros((n, 3))
        else:
            tr = _bcast(tr, n, object)
            given = np.array([v is not None and v == v and v != "" for v in tr], dtype=bool)  # v == v: not NaN
            tr = np.where(given, tr, "forward").astype(str)
            bad = ~np.isin(tr, ("forward", "reverse"))
            if bad.any():
                raise ValueError(f"travel must be 'forward' or 'reverse', got {tr[bad][0]!r}")
            # a row without travel: motion 0, the mean of both passes (contracts §3; terms are
            # linear in the motion)
            sign = np.where(given, np.where(tr == "forward", 1.0, -1.0), 0.0)
            motion = np.repeat(sign[:, None], 3, axis=1)
    return {"temperature_c": temp, "cutting": cutting, "motion": motion}


class _Term:
    """Shared predict / serialisation for linear terms."""

    theta: np.ndarray

    def basis(self, pos_mm: np.ndarray, state: dict) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict(self, x_mm, y_mm, z_mm, state=None):
        """(dx_um, dy_um, dz_um) of this term at the points (n,) each."""
        x, y, z = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in (x_mm, y_mm, z_mm)))
        pos = np.column_stack([x, y, z])
        st = prepare_state(pos.shape[0], state)
        d = self.basis(pos, st) @ np.asarray(self.theta, dtype=float)
        return d[:, 0], d[:, 1], d[:, 2]

    def __eq__(self, other):
        return type(self) is type(other) and self.to_dict() == other.to_dict()


def _axis(a: str) -> int:
    return AXES.index(a)


@register_term("squareness")
class SquarenessTerm(_Term):
    """Plane PQ, theta = [urad]: ΔP += urad * q_mm * 1e-3 um (XY: Δx += α y; YZ: Δy += α z; ZX: Δz += α x)."""

    def __init__(self, plane: str, theta):
        self.plane = plane
        self.theta = np.asarray(theta, dtype=float).reshape(1)

    def basis(self, pos, state):
        out = np.zeros((pos.shape[0], 3, 1))
        out[:, _axis(self.plane[0]), 0] = pos[:, _axis(self.plane[1])] * UM_PER_URAD_MM
        return out

    def to_dict(self):
        return {"plane": self.plane, "theta": self.theta.tolist()}

    @classmethod
    def from_dict(cls, d):
        return cls(d["plane"], d["theta"])


@register_term("reversal")
class ReversalTerm(_Term):
    """Component PQ, theta = [um] (forward minus reverse): ΔQ += motion_P * um / 2,
    motion_P = +1 while P moves toward +P, -1 toward -P, 0 at rest / mean of both."""

    def __init__(self, component: str, theta):
        self.component = component
        self.theta = np.asarray(theta, dtype=float).reshape(1)

    def basis(self, pos, state):
        out = np.zeros((pos.shape[0], 3, 1))
        out[:, _axis(self.component[1]), 0] = 0.5 * state["motion"][:, _axis(self.component[0])]
        return out

    def to_dict(self):
        return {"component": self.component, "theta": self.theta.tolist()}

    @classmethod
    def from_dict(cls, d):
        return cls(d["component"], d["theta"])


@register_term("periodic")
class PeriodicTerm(_Term):
    """Component PQ, theta = [a_um, b_um]: ΔQ += a sin(2π p/period) + b cos(2π p/period),
    p the absolute machine coordinate of P; amplitude sqrt(a²+b²), phase atan2(b, a)."""

    def __init__(self, component: str, period_mm: float, theta):
        self.component = component
        self.period_mm = float(period_mm)
        self.theta = np.asarray(theta, dtype=float).reshape(2)

    def basis(self, pos, state):
        out = np.zeros((pos.shape[0], 3, 2))
        w = 2.0 * np.pi * pos[:, _axis(self.component[0])] / self.period_mm
        q = _axis(self.component[1])
        out[:, q, 0] = np.sin(w)
        out[:, q, 1] = np.cos(w)
        return out

    def period_derivative(self, pos) -> np.ndarray:
        """(n, 3) dΔ/d(period) at the points pos (n, 3), um per mm: with w = 2π p / period,
        -(w / period) (a cos w - b sin w) along Q."""
        out = np.zeros((pos.shape[0], 3))
        w = 2.0 * np.pi * pos[:, _axis(self.component[0])] / self.period_mm
        a, b = self.theta
        out[:, _axis(self.component[1])] = -(w / self.period_mm) * (a * np.cos(w) - b * np.sin(w))
        return out

    def to_dict(self):
        return {"component": self.component, "period_mm": self.period_mm, "theta": self.theta.tolist()}

    @classmethod
    def from_dict(cls, d):
        return cls(d["component"], d["period_mm"], d["theta"])


class _ShapeTerm(_Term):
    """A line-free spline shape s(p) of component PQ's moving axis times a state factor."""

    def __init__(self, component: str, spline: LineFreeSpline, theta, n_extra: int = 0):
        self.component = component
        self.spline = spline
        self.theta = np.asarray(theta, dtype=float).reshape(spline.k + n_extra)

    def factor(self, pos, state) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def design(self, p_mm) -> np.ndarray:
        """(m, len(theta)) the shape's basis at moving-axis positions p_mm (m,)."""
        return self.spline.design(p_mm)

    @property
    def p_mid_mm(self) -> float:
        """Middle of the shape's domain, mm: the pivot of a slope beside the line-free shape (an
        Abbe tilt, a positioning scale)."""
        return 0.5 * (self.spline.lo + self.spline.hi)

    def _slope_column(self, p_mm) -> np.ndarray:
        """(m, 1) p - p_mid at positions p_mm (m,), held at its end values beyond the domain, as
        the spline part is."""
        p = np.clip(np.asarray(p_mm, dtype=float), self.spline.lo, self.spline.hi)
        return (p - self.p_mid_mm)[:, None]

    def basis(self, pos, state):
        f = self.factor(pos, state)
        out = np.zeros((pos.shape[0], 3, self.theta.size))
        nz = f != 0.0
        if np.any(nz):
            out[nz, _axis(self.component[1]), :] = self.design(pos[nz, _axis(self.component[0])]) * f[nz, None]
        return out

    def size_design(self, p_mm) -> np.ndarray:
        """(m, len(theta)) the basis of the part of the term whose largest value is its reported
        size (:func:`diagnosis.effects.base.shape_summary`): the whole :meth:`design` here."""
        return self.design(p_mm)

    def shape(self, p_mm) -> np.ndarray:
        """The shape s(p) (um/°C, um or urad) at moving-axis positions p_mm."""
        p = np.asarray(p_mm, dtype=float)
        return (self.design(p.ravel()) @ self.theta).reshape(p.shape)

    def extra_evidence(self, theta: np.ndarray, cov: np.ndarray) -> dict:
        """Evidence entries for parameters beyond the line-free spline's (none here)."""
        return {}

    def to_dict(self):
        return {"component": self.component, "spline": self.spline.to_dict(), "theta": self.theta.tolist()}


class _SlopedShapeTerm(_ShapeTerm):
    """A line-free shape s(p) plus, if ``sloped``, a slope about the middle of its domain:
    theta = [s coefficients..., slope (um/mm) if ``sloped``]; the slope is reported per metre
    (or, in um/mm = mrad, in urad) as ``evidence[slope_key]``."""

    def __init__(self, component: str, spline: LineFreeSpline, theta, sloped: bool):
        self.sloped = bool(sloped)
        super().__init__(component, spline, theta, n_extra=int(self.sloped))

    def design(self, p_mm) -> np.ndarray:
        s = self.spline.design(p_mm)
        return np.hstack([s, self._slope_column(p_mm)]) if self.sloped else s

    @property
    def slope_key(self) -> str:  # pragma: no cover - each term names its slope
        """The evidence entry of the slope."""
        raise NotImplementedError

    def extra_evidence(self, theta, cov) -> dict:
        """The slope (x 1e3: um/m, or urad for a slope in um/mm) with its sd."""
        if not self.sloped:
            return {}
        k = self.spline.k
        return {self.slope_key: float(theta[k] * 1e3), self.slope_key + "_sd": float(np.sqrt(max(cov[k, k], 0.0)) * 1e3)}

    def to_dict(self):
        return {**super().to_dict(), "sloped": self.sloped}


@register_term("thermal")
class ThermalTerm(_SlopedShapeTerm):
    """Component PQ: ΔQ += (T - 20 °C) * (g(p) + slope * (p - p_mid)), g line-free (um/°C),
    the slope (um/mm per °C, reported in urad/°C) only if ``sloped``.

    The slope is the component's line changing with temperature: the squareness of plane PQ
    changing as the structure warms (a column tilting). A straightness run at one temperature
    sees it as a line, taken by its set-up line; diagonals measured at different temperatures
    see it. The reported size is max |g| (the shape, ISO 230-1's straightness is line-free);
    the slope is in the evidence.

    On an axis' positioning component ``"PP"`` (outside contracts §2, as
    :class:`PositioningTerm`): ΔP += (T - 20 °C) e(p), the change of P's positioning error with
    temperature; its slope is the axis' thermal expansion (um/m per °C: the scale's or the
    screw's expansion against the workpiece's, ISO 230-3), part of the reported size as the
    scale is of a positioning error's, and in the evidence as ``expansion_um_per_m_per_c``.
    """

    def __init__(self, component: str, spline: LineFreeSpline, theta, sloped: bool = False):
        super().__init__(component, spline, theta, sloped)

    @property
    def on_positioning(self) -> bool:
        return self.component[0] == self.component[1]

    @property
    def slope_key(self) -> str:
        return "expansion_um_per_m_per_c" if self.on_positioning else "slope_urad_per_c"

    def size_design(self, p_mm) -> np.ndarray:
        D = self.design(p_mm)
        if self.on_positioning:
            return D
        return np.hstack([D[:, : self.spline.k], np.zeros((D.shape[0], D.shape[1] - self.spline.k))])

    def factor(self, pos, state):
        return state["temperature_c"] - REFERENCE_TEMPERATURE_C

    @classmethod
    def from_dict(cls, d):
        # models registered before the slope have none
        return cls(d["component"], LineFreeSpline.from_dict(d["spline"]), d["theta"], sloped=bool(d.get("sloped", False)))


class BetweenTargetsTerm(_ShapeTerm):
    """Component PQ's form between its straightness targets: ΔQ += s(p), s the line-free
    spline's shapes ``null_basis`` (k, j) spans, which vanish at every target, theta (j,).

    Not an effect and never in a model (so not registered): the form a component's runs did not
    sample, weighed only as another explanation of an effect the diagonals carry
    (``diagnosis.core._between_target_forms``)."""

    def __init__(self, component: str, spline: LineFreeSpline, null_basis: np.ndarray, theta):
        self.component = component
        self.spline = spline
        self.null_basis = np.asarray(null_basis, dtype=float)
        self.theta = np.asarray(theta, dtype=float).reshape(self.null_basis.shape[1])

    def design(self, p_mm) -> np.ndarray:
        return self.spline.design(p_mm) @ self.null_basis

    def factor(self, pos, state):
        return np.ones(pos.shape[0])


@register_term("load")
class LoadTerm(_ShapeTerm):
    """Component PQ: ΔQ += h(p) when condition = cutting, h line-free (um)."""

    def factor(self, pos, state):
        return state["cutting"].astype(float)

    @classmethod
    def from_dict(cls, d):
        return cls(d["component"], LineFreeSpline.from_dict(d["spline"]), d["theta"])


@register_term("abbe")
class AbbeTerm(_ShapeTerm):
    """Component PQ, offset axis R: ΔQ += ε(p)[urad] * (r - r_ref)[mm] * 1e-3 um, with
    ε(p) = s(p) + tilt * (p - p_mid) + level: s line-free, ``tilt`` (urad/mm) the slope of the
    angular error about the middle of s's domain, ``level`` (urad) its constant part.
    theta = [s coefficients..., tilt if ``tilted``, level if ``levelled``].

    The tilt is what a bowed guideway gives its carriage's pitch or yaw; it makes ΔQ bilinear in
    (p, r). Straightness runs do not see it (at a fixed r it is a line along the run, taken by the
    set-up line), diagonals do (along a body diagonal it is quadratic in the path). The level adds
    (r - r_ref) times a constant to ΔQ: with R the third axis that is a squareness of plane QR
    (up to a rigid rotation), carried there; with R = Q (an offset along the deviation's own
    axis) it is a scale of Q that no squareness carries, and only diagonals see it.

    ``r_ref_mm`` is where the fitted straightness shape already contains ε (the mean offset of
    the component's runs): the straightness shape is f(p) + s(p) r_ref, so the sum is f + ε r,
    exactly DESIGN's term with r the absolute coordinate of the offset axis.
    """

    def __init__(self, component: str, offset_axis: str, r_ref_mm: float, spline: LineFreeSpline, theta,
                 tilted: bool = False, levelled: bool = False):
        self.tilted = bool(tilted)
        self.levelled = bool(levelled)
        super().__init__(component, spline, theta, n_extra=int(self.tilted) + int(self.levelled))
        self.offset_axis = offset_axis
        self.r_ref_mm = float(r_ref_mm)

    @property
    def tilt_urad_per_mm(self) -> float:
        return float(self.theta[self.spline.k]) if self.tilted else 0.0

    @property
    def level_urad(self) -> float:
        return float(self.theta[-1]) if self.levelled else 0.0

    def design(self, p_mm) -> np.ndarray:
        cols = [self.spline.design(p_mm)]
        if self.tilted:
            cols.append(self._slope_column(p_mm))
        if self.levelled:
            cols.append(np.ones((cols[0].shape[0], 1)))
        return np.hstack(cols) if len(cols) > 1 else cols[0]

    def extra_evidence(self, theta, cov) -> dict:
        """The tilt (urad per metre of travel) and the level (urad), with their sd."""
        out, k = {}, self.spline.k
        if self.tilted:
            out["tilt_urad_per_m"] = float(theta[k] * 1e3)
            out["tilt_urad_per_m_sd"] = float(np.sqrt(max(cov[k, k], 0.0)) * 1e3)
        if self.levelled:
            out["level_urad"] = float(theta[-1])
            out["level_urad_sd"] = float(np.sqrt(max(cov[-1, -1], 0.0)))
        return out

    def factor(self, pos, state):
        return (pos[:, _axis(self.offset_axis)] - self.r_ref_mm) * UM_PER_URAD_MM

    def to_dict(self):
        return {**super().to_dict(), "offset_axis": self.offset_axis, "r_ref_mm": self.r_ref_mm,
                "tilted": self.tilted, "levelled": self.levelled}

    @classmethod
    def from_dict(cls, d):
        # models registered before the tilt and the level have neither
        return cls(d["component"], d["offset_axis"], d["r_ref_mm"], LineFreeSpline.from_dict(d["spline"]), d["theta"],
                   tilted=bool(d.get("tilted", False)), levelled=bool(d.get("levelled", False)))


@register_term("positioning")
class PositioningTerm(_SlopedShapeTerm):
    """Axis P's positioning error (ISO 230-2's linear deviation E_PP), component ``"PP"``:
    ΔP += e(p) um, e(p) = s(p) + scale * (p - p_mid), s line-free over the domain, ``scale``
    (um/mm) its slope about the middle of the domain, if ``sloped``.
    theta = [s coefficients..., scale if ``sloped``].

    Outside the straightness-only model (contracts §2): a straightness run of P measures across
    P, one of another axis holds P fixed (a constant, taken by the set-up line), so only runs
    along which P moves with a measuring direction that has a P part see it: the diagonals
    (ISO 230-6). A constant part of e is a shift of P's origin that no run sees. Held at its end
    values beyond the domain, as the other shapes.
    """

    def __init__(self, component: str, spline: LineFreeSpline, theta, sloped: bool = True):
        super().__init__(component, spline, theta, sloped)

    @property
    def slope_key(self) -> str:
        return "scale_um_per_m"

    def factor(self, pos, state):
        return np.ones(pos.shape[0])

    @classmethod
    def from_dict(cls, d):
        return cls(d["component"], LineFreeSpline.from_dict(d["spline"]), d["theta"], sloped=bool(d.get("sloped", True)))
