"""Smooth random profiles with irregular local features and zero least-squares line.

A :class:`Shape` is a low-order Fourier series over the travel plus a few Gaussian bumps, with its
least-squares reference line over the travel removed and then scaled to a target size (peak-to-
valley or max |value|). Low-order polynomials follow the Fourier part but not the bumps: that is
the seed paper's point (its 7th-order polynomial leaves 20-46 µm, its B-spline 3.6-8 µm).

Everything that defines a shape is stored in the dataclass, so a shape serialises to JSON and
rebuilds exactly (no random state involved).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

#: Uniform grid (points over the travel) on which the size (P-V / max |.|) is measured: the
#: extremes of a profile whose finest feature is 4 % of travel wide are found to ~1e-5 relative.
GRID_POINTS = 4001
#: The reference line is the *continuous* least-squares line over the travel (ISO 230-1 reference
#: over the whole travel), integrated by composite Gauss-Legendre quadrature: 64 panels x 16
#: nodes integrate the 7 harmonics and the narrowest bumps (width 4 % = 2.6 panels) to ~1e-13.
QUAD_PANELS = 64
QUAD_NODES_PER_PANEL = 16

#: Gaussian bump widths (1-sigma), fraction of travel. The brief's floor of ~4 % keeps the features
#: resolvable with 25-60 targets per axis (spacing 1.7-4 % of travel): a feature must span >= 2
#: targets to be a machine error rather than noise.
BUMP_WIDTH_FRAC = (0.04, 0.08)
#: Bump centres are kept inside the travel (fraction) so that each is fully observable.
BUMP_CENTRE_FRAC = (0.1, 0.9)


@dataclass(frozen=True)
class Shape:
    """A profile over the travel [lo_mm, hi_mm] of one axis, in µm (or µrad for angular shapes).

    value(p) = scale * (raw(p) - line0 - line1 * u),  u = (p - lo_mm) / (hi_mm - lo_mm),
    raw(p) = sum_k cos_k cos(k π u) + sin_k sin(k π u) + sum_j A_j exp(-((p - c_j) / w_j)^2 / 2).

    (line0, line1) is raw's continuous least-squares line over the travel, so value has zero
    LS line (any dense sampling of the travel finds a line of ~0).
    Beyond the travel the same formula extrapolates (no error is raised).
    """

    lo_mm: float
    hi_mm: float
    cos: tuple[float, ...]
    sin: tuple[float, ...]
    bumps: tuple[tuple[float, float, float], ...]  # (centre_mm, width_mm, amplitude)
    line0: float
    line1: float
    scale: float

    def raw(self, p_mm: np.ndarray) -> np.ndarray:
        """Unscaled profile before line removal; p_mm shape (n,) -> (n,)."""
        p = np.asarray(p_mm, dtype=float)
        u = (p - self.lo_mm) / (self.hi_mm - self.lo_mm)
        out = np.zeros_like(u)
        if self.cos:
            k = np.arange(1, len(self.cos) + 1, dtype=float)
            ang = np.pi * np.multiply.outer(u, k)
            out = out + np.cos(ang) @ np.asarray(self.cos) + np.sin(ang) @ np.asarray(self.sin)
        for c, w, a in self.bumps:
            out = out + a * np.exp(-0.5 * ((p - c) / w) ** 2)
        return out

    def __call__(self, p_mm: np.ndarray) -> np.ndarray:
        """Profile value; p_mm (n,) mm -> (n,) µm."""
        p = np.asarray(p_mm, dtype=float)
        if self.scale == 0.0:
            return np.zeros_like(p)
        u = (p - self.lo_mm) / (self.hi_mm - self.lo_mm)
        return self.scale * (self.raw(p) - self.line0 - self.line1 * u)

    def grid(self, n: int = GRID_POINTS) -> np.ndarray:
        """Uniform grid of n points over the travel, mm."""
        return np.linspace(self.lo_mm, self.hi_mm, n)

    def to_dict(self) -> dict[str, Any]:
        return {
            "lo_mm": self.lo_mm, "hi_mm": self.hi_mm, "cos": list(self.cos), "sin": list(self.sin),
            "bumps": [list(b) for b in self.bumps], "line0": self.line0, "line1": self.line1,
            "scale": self.scale,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Shape":
        return cls(
            lo_mm=float(d["lo_mm"]), hi_mm=float(d["hi_mm"]),
            cos=tuple(float(v) for v in d["cos"]), sin=tuple(float(v) for v in d["sin"]),
            bumps=tuple(tuple(float(v) for v in b) for b in d["bumps"]),  # type: ignore[misc]
            line0=float(d["line0"]), line1=float(d["line1"]), scale=float(d["scale"]),
        )


def zero_shape(lo_mm: float, hi_mm: float) -> Shape:
    """The identically zero profile over [lo_mm, hi_mm]."""
    return Shape(lo_mm, hi_mm, (), (), (), 0.0, 0.0, 0.0)


def random_shape(
    rng: np.random.Generator,
    lo_mm: float,
    hi_mm: float,
    *,
    n_fourier: int,
    n_bumps: tuple[int, int] = (0, 0),
    bump_rel: tuple[float, float] = (0.15, 0.35),
    decay: float = 1.5,
    pv: float | None = None,
    max_abs: float | None = None,
) -> Shape:
    """Draw a random zero-LS-line profile over [lo_mm, hi_mm].

    Parameters
    ----------
    rng : random generator (all draws come from it, in a fixed order).
    lo_mm, hi_mm : travel of the axis, mm (lo_mm < hi_mm; any origin).
    n_fourier : number of Fourier harmonics k = 1..n_fourier; coefficient k ~ N(0, 1) / k**decay.
    n_bumps : inclusive range of the number of Gaussian bumps (local irregular features).
    bump_rel : range of bump amplitude relative to the P-V of the Fourier part; random sign.
    pv : scale so that the peak-to-valley (max - min on the travel grid) equals ``pv``.
    max_abs : instead, scale so that max |value| on the travel grid equals ``max_abs``.
        Exactly one of pv / max_abs must be given; 0 gives the zero shape.
    """
    if not hi_mm > lo_mm:
        raise ValueError(f"random_shape: travel must have hi_mm > lo_mm, got ({lo_mm}, {hi_mm})")
    if (pv is None) == (max_abs is None):
        raise ValueError("random_shape: give exactly one of pv= or max_abs=")
    length = hi_mm - lo_mm
    k = np.arange(1, n_fourier + 1, dtype=float)
    cos = rng.standard_normal(n_fourier) / k**decay
    sin = rng.standard_normal(n_fourier) / k**decay
    n_b = int(rng.integers(n_bumps[0], n_bumps[1] + 1)) if n_bumps[1] > 0 else 0
    centres = lo_mm + length * rng.uniform(*BUMP_CENTRE_FRAC, size=n_b)
    widths = length * rng.uniform(*BUMP_WIDTH_FRAC, size=n_b)
    rel = rng.uniform(*bump_rel, size=n_b) * rng.choice([-1.0, 1.0], size=n_b)
    # Bump amplitudes relative to the Fourier part's own size (after its line removal).
    fourier_only = Shape(lo_mm, hi_mm, tuple(cos), tuple(sin), (), 0.0, 0.0, 1.0)
    grid = fourier_only.grid()
    f_vals = _remove_line(grid, fourier_only.raw(grid), lo_mm, length, fourier_only)[0]
    f_pv = float(np.ptp(f_vals)) or 1.0
    bumps = tuple((float(c), float(w), float(r * f_pv)) for c, w, r in zip(centres, widths, rel))
    shape = Shape(lo_mm, hi_mm, tuple(map(float, cos)), tuple(map(float, sin)), bumps, 0.0, 0.0, 1.0)
    vals, line0, line1 = _remove_line(grid, shape.raw(grid), lo_mm, length, shape)
    size = float(np.ptp(vals)) if pv is not None else float(np.max(np.abs(vals)))
    target = float(pv if pv is not None else max_abs)
    scale = 0.0 if target == 0.0 or size == 0.0 else target / size
    return Shape(lo_mm, hi_mm, shape.cos, shape.sin, bumps, line0, line1, scale)


@lru_cache(maxsize=1)
def _unit_quadrature() -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes on [0, 1] and weights (sum 1)."""
    x, w = np.polynomial.legendre.leggauss(QUAD_NODES_PER_PANEL)
    edges = np.linspace(0.0, 1.0, QUAD_PANELS + 1)
    half = 0.5 * np.diff(edges)
    u = (edges[:-1, None] + half[:, None] * (x[None, :] + 1.0)).ravel()
    weights = (half[:, None] * w[None, :]).ravel()
    return u, weights


def _quadrature(lo_mm: float, length_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes (mm) over the travel and weights (fraction of travel)."""
    u, weights = _unit_quadrature()
    return lo_mm + u * length_mm, weights


def _ls_line(shape: "Shape", lo_mm: float, length_mm: float) -> tuple[float, float]:
    """Continuous least-squares line of shape.raw over the travel, in u = (p - lo)/length.

    With Legendre basis 1 and 2u - 1 (orthogonal on [0, 1], norms 1 and 1/3):
    c0 = ∫ raw du, c1 = 3 ∫ raw (2u - 1) du; line = c0 + c1 (2u - 1) = (c0 - c1) + 2 c1 u.
    """
    p, w = _quadrature(lo_mm, length_mm)
    raw = shape.raw(p)
    u = (p - lo_mm) / length_mm
    c0 = float(np.sum(w * raw))
    c1 = 3.0 * float(np.sum(w * raw * (2.0 * u - 1.0)))
    return c0 - c1, 2.0 * c1


def _remove_line(grid_mm: np.ndarray, raw: np.ndarray, lo_mm: float, length_mm: float, shape: "Shape"):
    """Remove the continuous LS line of ``shape`` from its grid values: (residual, line0, line1)."""
    line0, line1 = _ls_line(shape, lo_mm, length_mm)
    u = (grid_mm - lo_mm) / length_mm
    return raw - line0 - line1 * u, line0, line1
