"""Truerail closed-loop diagnosis: effects the straightness-only model lacks (contracts §2).

Pure numerics (numpy, scipy, ``fitting``); no I/O. Entry point :func:`diagnose` (v1 columns in,
:class:`Diagnosis` out: ``to_report(machine_id, model_version)`` is the contracts §3 JSON,
``extended_model()`` a :class:`fitting.SpatialModel` with the effects as terms). Effects live
one per module in :mod:`diagnosis.effects`, behind one interface, registered in
:data:`diagnosis.effects.EFFECTS`; their model terms (registered in ``fitting.TERMS``) in
:mod:`diagnosis.terms`.
"""

from .core import DEFAULT_FOLDS, Diagnosis, FoundEffect, diagnose
from .effects import EFFECTS, Candidate, Context, Effect
from .terms import AbbeTerm, LoadTerm, PeriodicTerm, ReversalTerm, SquarenessTerm, ThermalTerm

__all__ = ["diagnose", "Diagnosis", "FoundEffect", "DEFAULT_FOLDS", "EFFECTS", "Candidate", "Context", "Effect",
           "SquarenessTerm", "ThermalTerm", "ReversalTerm", "PeriodicTerm", "LoadTerm", "AbbeTerm"]
