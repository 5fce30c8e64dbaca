"""Objectives, in OBJECTIVES by the name a recipe's ``objective.name`` gives: ``colonadapter`` (self-supervised,
ColonAdapter, its main phase a weighted sum of the OBJECTIVE_TERMS in :mod:`.pair_terms`), ``conf_regr3d``
(supervised pretraining) and ``cross_view_completion`` (CroCo's pretext task, the stage before it)."""

from . import pair_terms  # noqa: F401  (registers the ColonAdapter terms in OBJECTIVE_TERMS)
from .base import Objective, config_or_fields
from .colonadapter import ColonAdapterObjective, build_network
from .colonadapter_config import ColonAdapterConfig
from .completion import CompletionConfig, CrossViewCompletion
from .pair_geometry import PairGeometry, Predictions, Snippet, pair_geometry, snippet_frames
from .supervised import SupervisedConfig, SupervisedObjective
from .terms import TermSpec, resolve_terms, weighted_sum

__all__ = [
    "Objective",
    "config_or_fields",
    "ColonAdapterConfig",
    "ColonAdapterObjective",
    "build_network",
    "PairGeometry",
    "Predictions",
    "Snippet",
    "pair_geometry",
    "snippet_frames",
    "SupervisedConfig",
    "SupervisedObjective",
    "CompletionConfig",
    "CrossViewCompletion",
    "TermSpec",
    "resolve_terms",
    "weighted_sum",
]
