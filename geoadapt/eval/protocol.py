"""The interface of an evaluation protocol: an accumulator fed one batch of pair predictions at a time.

Protocols never hold frames: each keeps only per-image numbers (or a few 4 x 4 poses per frame), so a data set is
evaluated in one streaming pass whatever its length. A protocol joins ``geoadapt eval`` by registering its class
in :data:`geoadapt.registry.PROTOCOLS` in its own file::

    @PROTOCOLS.register("depth")
    class DepthProtocol(Protocol): ...
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Dict, List, Optional, Tuple

import numpy as np
import torch

from ..predict import Framing, PairPrediction

if TYPE_CHECKING:
    from .evaluate import EvalContext

__all__ = ["PairBatch", "Protocol", "summarise", "metric_rows"]


@dataclass
class PairBatch:
    """The ground truth of a batch of pairs (t, t') at the data set's own resolution (absent keys are None).

    Attributes:
        sequence: B sequence names.
        frame_index: ``[B, 2]`` indices of t and t'.
        depth: ``[B, H, W]`` ground-truth z-depth of frame t (0 where invalid).
        K: ``[B, 3, 3]`` ground-truth intrinsics of frame t at ``H x W``.
        world_from_cam: ``[B, 2, 4, 4]`` ground-truth poses of t and t'.
        framing: how the frames were brought to the model's input size.
    """

    sequence: List[str]
    frame_index: torch.Tensor
    framing: Framing
    depth: Optional[torch.Tensor] = None
    K: Optional[torch.Tensor] = None
    world_from_cam: Optional[torch.Tensor] = None


class Protocol:
    """Base class: built once per evaluation (:meth:`build`), ``update`` per batch, ``result`` at the end.

    Class attributes (what the evaluation pass checks and provides before any work starts):
        requires: ground-truth sample keys it needs (``depth``, ``K``, ``world_from_cam``).
        needs_poses: whether predictions must carry relative poses.
    """

    requires: ClassVar[Tuple[str, ...]] = ()
    needs_poses: ClassVar[bool] = False

    @classmethod
    def build(cls, context: "EvalContext") -> "Protocol":
        """The protocol for one evaluation; ``context`` holds the settings, the model and the frames' locations."""
        return cls()

    def update(self, prediction: PairPrediction, batch: PairBatch) -> None:
        raise NotImplementedError

    def result(self) -> Dict[str, Any]:
        """``{"metrics": {...}, "per_sequence": {...}, "settings": {...}}`` (and any further keys)."""
        raise NotImplementedError

    @classmethod
    def summary_rows(cls, result: Dict[str, Any]) -> List[Tuple[str, Any]]:
        """``(metric, value)`` of the headline numbers of ``result``, for the printed table."""
        return metric_rows("", result["metrics"])

    @classmethod
    def report_lines(cls, name: str, result: Dict[str, Any]) -> List[str]:
        """The lines ``results.md`` lists above the table for this protocol: its settings."""
        return [f"- {name}.{key}: {value}" for key, value in result.get("settings", {}).items()]


def metric_rows(prefix: str, metrics: Dict[str, Any]) -> List[Tuple[str, Any]]:
    """Nested metric dicts flattened to ``(prefix + "outer/inner", value)`` rows."""
    rows = []
    for key, value in metrics.items():
        if isinstance(value, dict):
            rows += metric_rows(f"{prefix}{key}/", value)
        else:
            rows.append((f"{prefix}{key}", value))
    return rows


def summarise(rows: List[Dict[str, float]], keys: Tuple[str, ...]) -> Dict[str, float]:
    """The mean over ``rows`` of each of ``keys`` (rows are per-image or per-sequence results)."""
    return {key: float(np.mean([row[key] for row in rows])) for key in keys}
