"""Reproduction of the seed paper (Feng et al. 2015) on a simulated machine like theirs.

``uv run python -m reproduction [--out DIR] [--seed N]``: prints the per-component table, the
diagonal validation, Table 1 and the smoothness figures side by side with the paper's numbers,
writes ``reproduction.json`` and the PNG figures. See :mod:`reproduction.paper`.
"""

from .paper import (
    EPS_UM,
    METHODS,
    PAPER_COMPONENTS,
    PAPER_TABLE1,
    PAPER_VALIDATION,
    Reproduction,
    ReproductionSetting,
    format_report,
    run,
    smoothness,
)

__all__ = ["EPS_UM", "METHODS", "PAPER_COMPONENTS", "PAPER_TABLE1", "PAPER_VALIDATION", "Reproduction",
           "ReproductionSetting", "format_report", "run", "smoothness", "write_outputs"]


def write_outputs(rep: Reproduction, out_dir) -> dict:
    """Write ``reproduction.json``, ``components.png``, ``diagonal_residuals.png`` and
    ``report.txt`` into ``out_dir`` (created); returns ``{name: path}``."""
    import json
    from pathlib import Path

    from .plots import plot_components, plot_diagonal_residuals

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "reproduction.json", "components_png": out / "components.png",
             "diagonal_png": out / "diagonal_residuals.png", "report": out / "report.txt"}
    paths["json"].write_text(json.dumps(rep.figures, indent=1, default=float))
    plot_components(rep, paths["components_png"])
    plot_diagonal_residuals(rep, paths["diagonal_png"])
    paths["report"].write_text(format_report(rep.figures) + "\n")
    return paths
