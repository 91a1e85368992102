"""Truerail numerical core: straightness component fits, the spatial model, ISO 230-1 evaluation.

Pure numerics (numpy, scipy): arrays in, arrays out, no I/O. Units in names: mm, um, urad.

Main entry points
-----------------
:func:`fit_component` (one component, all runs jointly), :func:`fit_machine` (v1 columns of one
machine -> :class:`MachineFit` with a :class:`SpatialModel`), :mod:`fitting.evaluate`
(straightness against least-squares / minimum-zone lines, Table 1 statistics, volumetric error).
Methods: :data:`METHODS` = ``lsq`` (default), ``bspline`` (seed paper), ``poly7``, ``linear``.
"""

from . import methods as _methods  # noqa: F401  registers the built-in methods
from ._ppoly import PiecewisePoly
from .component import (
    COMPONENTS,
    METHODS,
    TARGET_TOL_MM,
    ComponentData,
    ComponentFit,
    FitterOutput,
    fit_component,
    register_method,
)
from .evaluate import (
    ls_line,
    straightness_ls,
    straightness_minimum_zone,
    table1_stats,
    volumetric_error,
)
from .machine import MachineFit, fit_machine
from .spatial import TERMS, SpatialModel, register_term

#: Method of ``truerail fit`` when none is named: the GCV-tuned penalised least-squares cubic
#: spline, which reaches the noise floor where the seed paper's tolerance-driven ``bspline``
#: leaves up to its tolerance (9 um) of structure (README, "Fitting methods"; benchmarks/fitting).
DEFAULT_METHOD = "lsq"

__all__ = [
    "COMPONENTS",
    "DEFAULT_METHOD",
    "METHODS",
    "TARGET_TOL_MM",
    "TERMS",
    "ComponentData",
    "ComponentFit",
    "FitterOutput",
    "MachineFit",
    "PiecewisePoly",
    "SpatialModel",
    "fit_component",
    "fit_machine",
    "ls_line",
    "register_method",
    "register_term",
    "straightness_ls",
    "straightness_minimum_zone",
    "table1_stats",
    "volumetric_error",
]
