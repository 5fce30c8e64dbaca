"""Focal consistency: the focal estimated from each pass of a pair should agree."""

from __future__ import annotations

from typing import Tuple

import torch

from geoadapt.checks import check_same_shape, check_shape
from geoadapt.registry import LOSSES

from .common import LossModule, Terms

__all__ = ["focal_consistency_loss", "FocalConsistencyLoss"]


def focal_consistency_loss(focal_a: torch.Tensor, focal_b: torch.Tensor) -> Tuple[torch.Tensor, Terms]:
    """Mean over the batch of ``|f_a - f_b| / (f_a + f_b)``.

    The official code takes the L2 norm over the batch and halves it, so its value grows with the batch size;
    this per-sample mean does not (for a batch of one the two differ by the factor 2).

    Args:
        focal_a, focal_b: ``[B]`` focals (e.g. from :func:`geoadapt.geometry.estimate_focal` on X^(a;a), X^(b;b)).
    """
    check_shape(focal_a, "focal_a", "B")
    check_same_shape(focal_a, focal_b, "focal_a", "focal_b")
    relative = (focal_a - focal_b).abs() / (focal_a + focal_b).abs().clamp(min=1e-8)
    loss = relative.mean()
    return loss, {"focal_consistency": loss.detach()}


@LOSSES.register("focal_consistency")
class FocalConsistencyLoss(LossModule):
    """Module twin of :func:`focal_consistency_loss`."""

    function = staticmethod(focal_consistency_loss)
