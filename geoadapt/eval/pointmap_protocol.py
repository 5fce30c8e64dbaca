"""The point-map protocol: accuracy, completeness, sq_rel and rmse_log of view 0's cloud, with the model's own K.

Per frame t: the predicted depth (z of X^(0;0)) is brought back to the ground truth's grid and unprojected with
the model's own intrinsics (its Weiszfeld focal, principal point at the centre, moved to the source grid by the
framing); the ground-truth cloud is the ground-truth depth unprojected with the ground-truth K. The prediction is
scaled by the median depth ratio (the depth protocol's normalisation) and compared with
:func:`geoadapt.eval.metrics.pointmap_metrics`. Pixels are subsampled on a regular grid to at most ``max_points``
per frame so that the KD-tree stays fast at full resolution.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Dict, List

from ..geometry import depth_to_points, intrinsics_from_focal
from ..registry import PROTOCOLS
from .depth_protocol import MIN_DEPTH
from .metrics import pointmap_metrics
from .protocol import PairBatch, PairPrediction, Protocol, summarise

__all__ = ["PointmapProtocol"]

KEYS = ("accuracy", "completeness", "sq_rel", "rmse_log")


@PROTOCOLS.register("pointmap")
class PointmapProtocol(Protocol):
    """Accumulates per-frame point-map metrics.

    Args:
        max_depth: ground-truth cap (as the depth protocol's); None for none.
        max_points: pixels kept per frame (regular-grid subsampling).
    """

    requires = ("depth", "K")

    def __init__(self, max_depth: float = None, max_points: int = 20000) -> None:
        self.max_depth = math.inf if max_depth is None else float(max_depth)
        self.max_points = max_points
        self.rows: Dict[str, List[Dict[str, float]]] = defaultdict(list)
        self.skipped = 0

    @classmethod
    def build(cls, context) -> "PointmapProtocol":
        """At the evaluation's depth cap (``context.settings.max_depth``)."""
        return cls(context.settings.max_depth)

    def update(self, prediction: PairPrediction, batch: PairBatch) -> None:
        framing = batch.framing
        pred_depth, seen = framing.to_source(prediction.depth[:, None].double().cpu())
        height, width = framing.target
        own_K = framing.intrinsics_to_source(intrinsics_from_focal(prediction.focal.double().cpu(), height, width))
        # As in the depth protocol, predictions are floored at the lower cap (an untrained model may say z <= 0).
        pred_points = depth_to_points(pred_depth[:, 0].clamp_min(MIN_DEPTH), own_K)
        gt_depth = batch.depth.double().cpu()
        gt_points = depth_to_points(gt_depth, batch.K.double().cpu())
        valid = seen & (gt_depth > MIN_DEPTH) & (gt_depth < self.max_depth)
        stride = max(1, math.ceil(math.sqrt(gt_depth[0].numel() / self.max_points)))
        for image, name in enumerate(batch.sequence):
            mask = valid[image, ::stride, ::stride]
            if int(mask.sum()) < 3 or not float(prediction.focal[image]) > 0:
                # No usable ground truth, or a degenerate focal (an untrained model's): counted, not scored.
                self.skipped += 1
                continue
            self.rows[name].append(pointmap_metrics(pred_points[image, ::stride, ::stride],
                                                    gt_points[image, ::stride, ::stride], mask, align="median"))

    def result(self) -> Dict[str, Any]:
        rows = [row for sequence_rows in self.rows.values() for row in sequence_rows]
        if not rows:
            nan = {key: float("nan") for key in KEYS}
            return {"metrics": {**nan, "num_images": 0, "num_skipped": self.skipped}, "per_sequence": {},
                    "settings": {}, "notes": ["no frame had 3 valid ground-truth points and a positive focal"]}
        return {"metrics": {**summarise(rows, KEYS), "num_images": len(rows), "num_skipped": self.skipped},
                "per_sequence": {name: {**summarise(r, KEYS), "num_images": len(r)}
                                 for name, r in sorted(self.rows.items())},
                "settings": {"alignment": "median depth ratio per frame", "intrinsics": "model's own (Weiszfeld)",
                             "max_points_per_frame": self.max_points,
                             "max_depth": None if math.isinf(self.max_depth) else self.max_depth}}
