"""``SupervisedObjective``: DUSt3R's confidence-aware 3D regression on pairs with ground-truth depth and poses."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_choice, check_images, check_in_range, check_shape
from geoadapt.geometry import depth_to_points, se3_inverse, transform_points
from geoadapt.registry import LOSSES

from .common import Terms
from .matching import capture_cross_attention, matching_terms, token_correspondences
from .regression import conf_regr3d_loss

__all__ = ["SupervisedConfig", "SupervisedObjective", "ground_truth_points", "pair_correspondences"]


@dataclass
class SupervisedConfig:
    """Attributes:
        alpha: weight of ``-log C`` in the confidence-aware loss (DUSt3R: 0.2).
        match_weight: weight of an auxiliary term, not DUSt3R's: the first head of every decoder block's
            cross-attention is taught the true token correspondences (:mod:`.matching`), so that the decoders
            learn to find each token in the other view, which the regression alone teaches a small model last
            (0: off, DUSt3R's loss alone).
    """

    alpha: float = 0.2
    match_weight: float = 0.0

    def __post_init__(self) -> None:
        check_in_range(self.alpha, "SupervisedConfig.alpha", 0.0)
        check_in_range(self.match_weight, "SupervisedConfig.match_weight", 0.0)


def ground_truth_points(depth: torch.Tensor, K: torch.Tensor, world_from_cam: torch.Tensor) -> Tuple[torch.Tensor,
                                                                                                      torch.Tensor]:
    """Every view's ground-truth points in view 0's camera frame, and where they are valid.

    Args:
        depth: ``[B, S, H, W]`` z-depth, 0 where invalid; K: ``[B, S, 3, 3]``; world_from_cam: ``[B, S, 4, 4]``.

    Returns:
        ``(points [B, S, H, W, 3], valid [B, S, H, W])``.
    """
    dims = check_shape(depth, "batch['depth']", "B S H W")
    check_shape(K, "batch['K']", "B S 3 3", dims)
    check_shape(world_from_cam, "batch['world_from_cam']", "B S 4 4", dims)
    views = []
    for view in range(dims["S"]):
        view0_from_view = se3_inverse(world_from_cam[:, 0]) @ world_from_cam[:, view]
        views.append(transform_points(view0_from_view, depth_to_points(depth[:, view], K[:, view])))
    return torch.stack(views, dim=1), torch.isfinite(depth) & (depth > 0)


@LOSSES.register("conf_regr3d")
class SupervisedObjective(nn.Module):
    """Supervised pretraining on pairs: ``ConfLoss(Regr3D(L21, 'avg_dis'), alpha)`` of DUSt3R.

    The batch needs ``images [B, 2, 3, H, W]``, ``depth [B, 2, H, W]``, ``K [B, 2, 3, 3]`` and
    ``world_from_cam [B, 2, 4, 4]``. One phase, ``"main"``, optimising the model's trainable parameters.
    """

    phases = ("main",)

    def __init__(self, config: Optional[SupervisedConfig] = None, **options: Any) -> None:
        super().__init__()
        if config is not None and options:
            raise TypeError("give either a SupervisedConfig or its fields as keyword arguments, not both")
        self.config = config if config is not None else SupervisedConfig(**options)

    def parameter_groups(self, model: nn.Module) -> Dict[str, List[nn.Parameter]]:
        return {"main": [p for p in model.parameters() if p.requires_grad]}

    def forward(self, batch: Dict[str, Any], model: nn.Module, phase: str = "main") -> Tuple[torch.Tensor, Terms]:
        check_choice(phase, "phase", self.phases)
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


def pair_correspondences(batch: Dict[str, Any], gt_points: torch.Tensor, valid: torch.Tensor,
                         patch_size: int) -> List[Tuple[torch.Tensor, torch.Tensor]]:
    """Token correspondences view 0 -> view 1 (the first decoder's queries) and view 1 -> view 0 (the second's).

    ``gt_points [B, 2, H, W, 3]`` are in view 0's frame (:func:`ground_truth_points`).
    """
    view1_from_view0 = se3_inverse(se3_inverse(batch["world_from_cam"][:, 0]) @ batch["world_from_cam"][:, 1])
    depth, K = batch["depth"].to(gt_points.dtype), batch["K"].to(gt_points.dtype)
    first = token_correspondences(transform_points(view1_from_view0.to(gt_points.dtype), gt_points[:, 0]),
                                  valid[:, 0], depth[:, 1], K[:, 1], patch_size)
    second = token_correspondences(gt_points[:, 1], valid[:, 1], depth[:, 0], K[:, 0], patch_size)
    return [first, second]
