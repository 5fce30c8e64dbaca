"""``SupervisedObjective``: DUSt3R's confidence-aware 3D regression on pairs with ground-truth depth and poses."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_images, check_in_range
from geoadapt.plugins.losses.common import Terms
from geoadapt.plugins.losses.matching import capture_cross_attention, matching_terms
from geoadapt.plugins.losses.regression import conf_regr3d_loss
from geoadapt.plugins.losses.supervised import ground_truth_points, pair_correspondences
from geoadapt.registry import OBJECTIVES

from .base import Objective, config_or_fields

__all__ = ["SupervisedConfig", "SupervisedObjective"]


@dataclass
class SupervisedConfig:
    """Attributes:
        alpha: weight of ``-log C`` in the confidence-aware loss (DUSt3R: 0.2).
        match_weight: weight of an auxiliary term, not DUSt3R's: the first head of every decoder block's
            cross-attention is taught the true token correspondences (:mod:`geoadapt.plugins.losses.matching`), so that the decoders
            learn to find each token in the other view, which the regression alone teaches a small model last
            (0: off, DUSt3R's loss alone).
    """

    alpha: float = 0.2
    match_weight: float = 0.0

    def __post_init__(self) -> None:
        check_in_range(self.alpha, "SupervisedConfig.alpha", 0.0)
        check_in_range(self.match_weight, "SupervisedConfig.match_weight", 0.0)


@OBJECTIVES.register("conf_regr3d")
class SupervisedObjective(Objective):
    """Supervised pretraining on pairs: ``ConfLoss(Regr3D(L21, 'avg_dis'), alpha)`` of DUSt3R.

    The batch needs ``images [B, 2, 3, H, W]``, ``depth [B, 2, H, W]``, ``K [B, 2, 3, 3]`` and
    ``world_from_cam [B, 2, 4, 4]``. One phase, ``"main"``, optimising the model's trainable parameters.
    """

    phases = ("main",)

    def __init__(self, config: Optional[SupervisedConfig] = None, **options: Any) -> None:
        super().__init__()
        self.config = config_or_fields(SupervisedConfig, config, options)

    def forward(self, batch: Dict[str, Any], model: nn.Module, phase: str = "main") -> Tuple[torch.Tensor, Terms]:
        self.check_phase(phase)
        missing = [key for key in ("images", "depth", "K", "world_from_cam") if key not in batch]
        if missing:
            raise KeyError(f"supervised pretraining needs ground truth: the batch lacks {', '.join(missing)} "
                           f"(it has {', '.join(sorted(batch))})")
        check_images(batch["images"], "batch['images']", views=2)
        gt_points, valid = ground_truth_points(batch["depth"], batch["K"], batch["world_from_cam"])
        if self.config.match_weight > 0:
            with capture_cross_attention(_decoders(model)) as records:
                output = model(batch["images"])
        else:
            output = model(batch["images"])
        loss, terms = conf_regr3d_loss(output.points, output.conf, gt_points.to(output.points.dtype), valid,
                                       alpha=self.config.alpha)
        if self.config.match_weight > 0:
            match_loss, match = matching_terms(records, pair_correspondences(batch, gt_points, valid,
                                                                             model.patch_size))
            loss = loss + self.config.match_weight * match_loss
            terms = {**terms, **match}
        return loss, {**terms, "total": loss.detach()}


def _decoders(model: nn.Module) -> List[nn.ModuleList]:
    """The two decoders of a DUSt3R-family pair model, whose cross-attention the matching term supervises."""
    decoders = [getattr(model, name, None) for name in ("dec_blocks", "dec_blocks2")]
    if not all(isinstance(blocks, nn.ModuleList) for blocks in decoders):
        raise TypeError(f"objective.match_weight needs a DUSt3R-family pair model (dec_blocks, dec_blocks2 with "
                        f"cross_attn); got {type(model).__name__}")
    return decoders
