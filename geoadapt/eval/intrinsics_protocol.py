"""The intrinsics protocol: the Weiszfeld focal of X^(0;0) against the ground-truth focal.

Both at the model's input resolution: the ground truth K is moved there by the framing (the focal scales with the
resize; crops and pads leave it). The ground-truth focal is the mean of fx and fy.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Dict, List

import numpy as np

from ..registry import PROTOCOLS
from .protocol import PairBatch, PairPrediction, Protocol, summarise

__all__ = ["IntrinsicsProtocol"]

KEYS = ("focal_abs_rel", "focal_rel", "focal_abs_px")


@PROTOCOLS.register("intrinsics")
class IntrinsicsProtocol(Protocol):
    """Accumulates the focal error of every frame t: ``abs_rel = |f - f_gt| / f_gt``, the signed ``rel`` and the
    error in input pixels."""

    requires = ("K",)

    def __init__(self) -> None:
        self.rows: Dict[str, List[Dict[str, float]]] = defaultdict(list)

    def update(self, prediction: PairPrediction, batch: PairBatch) -> None:
        K = batch.framing.adjust_intrinsics(batch.K.double().cpu())
        gt = (K[:, 0, 0] + K[:, 1, 1]) / 2
        pred = prediction.focal.double().cpu()
        for name, p, g in zip(batch.sequence, pred.tolist(), gt.tolist()):
            self.rows[name].append({"focal_abs_rel": abs(p - g) / g, "focal_rel": (p - g) / g,
                                    "focal_abs_px": abs(p - g), "focal_pred": p, "focal_gt": g})

    def result(self) -> Dict[str, Any]:
        rows = [row for sequence_rows in self.rows.values() for row in sequence_rows]
        if not rows:
            raise ValueError("intrinsics protocol: no frame was evaluated")
        metrics = summarise(rows, KEYS)
        metrics["focal_abs_rel_median"] = float(np.median([row["focal_abs_rel"] for row in rows]))
        metrics["num_images"] = len(rows)
        return {"metrics": metrics,
                "per_sequence": {name: {**summarise(r, KEYS), "num_images": len(r)}
                                 for name, r in sorted(self.rows.items())},
                "settings": {"estimator": "weiszfeld (DUSt3R, 10 iterations, principal point at the centre)"}}
