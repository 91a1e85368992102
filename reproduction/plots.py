"""Figures of the reproduction (matplotlib, Agg backend, PNG).

- :func:`plot_components`: measured profile vs every method's curve per component, with the
  bspline control points (the paper's Figs. 4-9 in six panels).
- :func:`plot_diagonal_residuals`: residual after compensation along the XY diagonal, X, Y, Z,
  one curve per method (the paper's Fig. 10).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


from .paper import measured_profile  # noqa: E402

__all__ = ["plot_components", "plot_diagonal_residuals", "PANEL_ORDER"]

#: Panel order of the paper's Figs. 4-9 (X: Z then Y; Y: Z then X; Z: X then Y).
PANEL_ORDER = ("XZ", "XY", "YZ", "YX", "ZX", "ZY")
_STYLE = {"bspline": ("C0", "-"), "poly7": ("C3", "--"), "linear": ("C2", ":"), "lsq": ("C1", "-.")}
#: Points per curve on the plotting grid.
_GRID = 800
DPI = 120


def _minus_ls(p, f):
    b, a = np.polyfit(p, f, 1)
    return a, b


def plot_components(rep, path) -> Path:
    """Six panels: target averages of the measured profile (set-up line removed), every method's
    curve against the same reference line, bspline control points. Returns the PNG path."""
    path = Path(path)
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), constrained_layout=True)
    for ax, c in zip(axes.ravel(), PANEL_ORDER):
        src = rep.setting.x_source if c[0] == "X" else "no_load"
        p, e = measured_profile(rep.columns, c, src)
        ax.plot(p, e, "k.", ms=5, label="measured (target mean)")
        grid = np.linspace(p.min(), p.max(), _GRID)
        for m, model in rep.models.items():
            f = model.components[c]
            a, b = _minus_ls(p, f(p))  # the measured profile's reference: its LS line at the targets
            col, ls = _STYLE.get(m, ("C7", "-"))
            ax.plot(grid, f(grid) - a - b * grid, color=col, ls=ls, lw=1.3, label=m)
            if m == "bspline":
                xc = np.asarray(f.stats.get("control_positions_mm", []), float)
                if xc.size:
                    ax.plot(xc, f(xc) - a - b * xc, "o", mfc="none", mec=col, ms=8, label="bspline control points")
        ax.set_title(f"{c}: δ{c[1].lower()}({c[0].lower()}), {'machined surface' if src == 'cutting' else 'no load'}")
        ax.set_xlabel(f"{c[0]} position (mm)")
        ax.set_ylabel(f"{c[1]} deviation (µm)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle("Straightness components: measured vs models (cf. paper Figs. 4-9)")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_diagonal_residuals(rep, path) -> Path:
    """Residual after compensation (end-point line removed) along the diagonal, per direction."""
    path = Path(path)
    val = rep.figures["validation"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True, constrained_layout=True)
    for ax, d in zip(axes, "XYZ"):
        s = np.asarray(val[d]["s_mm"])
        for m, r in val[d]["methods"].items():
            col, ls = _STYLE.get(m, ("C7", "-"))
            t = r["table1"]
            ax.plot(s, r["residual_um"], color=col, ls=ls, marker=".", ms=3, lw=1.2,
                    label=f"{m}: P-V {t['fluctuation_um']:.1f} µm")
        ax.set_ylabel(f"{d} residual (µm)")
        ax.set_title(f"direction {d}: before compensation {val[d]['before_um']:.1f} µm P-V")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    axes[-1].set_xlabel("distance along the XY diagonal (mm)")
    fig.suptitle("Diagonal residual after compensation (cf. paper Fig. 10)")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
