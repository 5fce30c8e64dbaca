"""The paper's depth protocol: z of view 0's point map from the pair (t, t+1), per-image median scaling.

Per image: the prediction is brought back to the ground truth's pixel grid (:meth:`Framing.to_source`; pixels the
model did not see are excluded), valid pixels are ``min_depth < gt < max_depth`` (the data set's cap), the
prediction is scaled by ``median(gt) / median(pred)``, clamped to the caps, and the 7 Monodepth2 metrics are
computed (:func:`geoadapt.eval.metrics.depth_metrics`). Results are means over images, plus the mean and standard
deviation of the scale ratio; also per sequence.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from ..registry import PROTOCOLS
from .metrics import DEPTH_METRIC_KEYS, depth_metrics
from .protocol import PairBatch, PairPrediction, Protocol, summarise

__all__ = ["MIN_DEPTH", "DepthProtocol", "image_depth_metrics"]

MIN_DEPTH = 1e-3
"""The Monodepth2 protocol's lower cap."""


def image_depth_metrics(pred: torch.Tensor, gt: torch.Tensor, min_depth: float,
                        max_depth: float) -> Optional[Dict[str, float]]:
    """One image's metrics (``pred``, ``gt`` ``[H, W]``) as the protocol computes them; None without a valid pixel.

    Pixels with ``gt`` 0 are invalid; a non-positive prediction would break the log, so it is floored.
    """
    if not bool(((gt > min_depth) & (gt < max_depth)).any()):
        return None
    return depth_metrics(pred.clamp_min(min_depth), gt, min_depth, max_depth)


@PROTOCOLS.register("depth")
class DepthProtocol(Protocol):
    """Accumulates per-image depth metrics.

    Args:
        max_depth: upper cap in the data set's units (None: no cap, stated as such in the report).
        min_depth: lower cap.
    """

    requires = ("depth",)

    def __init__(self, max_depth: float = None, min_depth: float = MIN_DEPTH) -> None:
        self.min_depth = min_depth
        self.max_depth = math.inf if max_depth is None else float(max_depth)
        self.rows: Dict[str, List[Dict[str, float]]] = defaultdict(list)

    @classmethod
    def build(cls, context) -> "DepthProtocol":
        """At the evaluation's depth cap (``context.settings.max_depth``)."""
        return cls(context.settings.max_depth)

    def update(self, prediction: PairPrediction, batch: PairBatch) -> None:
        pred, seen = batch.framing.to_source(prediction.depth[:, None].double().cpu())
        gt = batch.depth.double().cpu() * seen
        for image, (pred_image, gt_image) in enumerate(zip(pred[:, 0], gt)):
            metrics = image_depth_metrics(pred_image, gt_image, self.min_depth, self.max_depth)  # unseen: gt 0
            if metrics is not None:
                self.rows[batch.sequence[image]].append(metrics)

    def result(self) -> Dict[str, Any]:
        rows = [row for sequence_rows in self.rows.values() for row in sequence_rows]
        if not rows:
            raise ValueError("depth protocol: no image had a valid ground-truth pixel "
                             f"({self.min_depth} < depth < {self.max_depth})")

        def block(selected: List[Dict[str, float]]) -> Dict[str, float]:
            ratios = [row["scale_ratio"] for row in selected]
            return {**summarise(selected, DEPTH_METRIC_KEYS), "scale_ratio_mean": float(np.mean(ratios)),
                    "scale_ratio_std": float(np.std(ratios)), "num_images": len(selected)}

        return {"metrics": block(rows), "per_sequence": {name: block(r) for name, r in sorted(self.rows.items())},
                "settings": {"min_depth": self.min_depth,
                             "max_depth": None if math.isinf(self.max_depth) else self.max_depth,
                             "median_scaling": "per image"}}
