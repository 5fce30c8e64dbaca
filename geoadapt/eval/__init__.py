"""Evaluation: metrics and protocols (everything of :mod:`geoadapt.eval.metrics`)."""

from geoadapt.eval import metrics
from geoadapt.eval.metrics import *  # noqa: F401,F403 (re-exports exactly metrics.__all__)

__all__ = list(metrics.__all__)
