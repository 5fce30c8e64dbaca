"""``SupervisedObjective``: DUSt3R's confidence-aware 3D regression on pairs with ground-truth depth and poses."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_choice, check_images, check_in_range, check_shape
from geoadapt.geometry import axis_angle_to_matrix, depth_to_points, se3_inverse, transform_points
from geoadapt.output import GeometryOutput
from geoadapt.registry import LOSSES

from .common import Terms, mean_distance
from .regression import conf_regr3d_loss

__all__ = ["SupervisedConfig", "SupervisedObjective", "ground_truth_points", "relative_pose_loss"]


@dataclass
class SupervisedConfig:
    """Attributes:
        alpha: weight of ``-log C`` in the confidence-aware loss (DUSt3R: 0.2).
        relative_pose_weight: weight of an auxiliary term, not DUSt3R's: a small head that belongs to the objective
            regresses view 1's pose in view 0's frame from the second decoder's pooled tokens, so that the
            decoders learn the motion between the views directly (0: off, DUSt3R's loss alone).
        decoder_dim: the width of the model's decoder tokens, which that head reads (``dust3r_mini``: 128).
    """

    alpha: float = 0.2
    relative_pose_weight: float = 0.0
    decoder_dim: int = 128

    def __post_init__(self) -> None:
        check_in_range(self.alpha, "SupervisedConfig.alpha", 0.0)
        check_in_range(self.relative_pose_weight, "SupervisedConfig.relative_pose_weight", 0.0)
        check_in_range(self.decoder_dim, "SupervisedConfig.decoder_dim", 1)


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
        # Thrown away after pretraining, as CroCo's pixel head is: the backbone stays DUSt3R's.
        self.pose_head = (nn.Sequential(nn.Linear(self.config.decoder_dim, self.config.decoder_dim), nn.GELU(),
                                        nn.Linear(self.config.decoder_dim, 6))
                          if self.config.relative_pose_weight > 0 else None)

    def parameter_groups(self, model: nn.Module) -> Dict[str, List[nn.Parameter]]:
        head = list(self.pose_head.parameters()) if self.pose_head is not None else []
        return {"main": [p for p in model.parameters() if p.requires_grad] + head}

    def forward(self, batch: Dict[str, Any], model: nn.Module, phase: str = "main") -> Tuple[torch.Tensor, Terms]:
        check_choice(phase, "phase", self.phases)
        missing = [key for key in ("images", "depth", "K", "world_from_cam") if key not in batch]
        if missing:
            raise KeyError(f"supervised pretraining needs ground truth: the batch lacks {', '.join(missing)} "
                           f"(it has {', '.join(sorted(batch))})")
        check_images(batch["images"], "batch['images']", views=2)
        gt_points, valid = ground_truth_points(batch["depth"], batch["K"], batch["world_from_cam"])
        if self.pose_head is None:
            output, pose_tokens = model(batch["images"]), None
        else:
            output, pose_tokens = self._output_and_pose_tokens(batch["images"], model)
        loss, terms = conf_regr3d_loss(output.points, output.conf, gt_points.to(output.points.dtype), valid,
                                       alpha=self.config.alpha)
        if pose_tokens is not None:
            pose_loss, pose_terms = relative_pose_loss(self.pose_head(pose_tokens.mean(1)), batch["world_from_cam"],
                                                       gt_points, valid)
            loss = loss + self.config.relative_pose_weight * pose_loss
            terms = {**terms, **pose_terms}
        return loss, {**terms, "total": loss.detach()}

    def _output_and_pose_tokens(self, images: torch.Tensor, model: nn.Module) -> Tuple[GeometryOutput, torch.Tensor]:
        """The model's output and the second decoder's last tokens ``[B, N, D]``, from one pass."""
        if not callable(getattr(model, "decode_pair", None)):
            raise TypeError(f"objective.relative_pose_weight needs a pair backbone with decode_pair() (DUSt3R); "
                            f"got {type(model).__name__}")
        outputs1, outputs2, _ = model.decode_pair(images[:, 0], images[:, 1])
        if outputs2[-1].shape[-1] != self.config.decoder_dim:
            raise ValueError(f"objective.decoder_dim is {self.config.decoder_dim} but the model's decoder tokens are "
                             f"{outputs2[-1].shape[-1]} wide")
        return model.output_from_decoded(outputs1, outputs2, tuple(images.shape[-2:])), outputs2[-1]


def relative_pose_loss(predicted: torch.Tensor, world_from_cam: torch.Tensor, gt_points: torch.Tensor,
                       valid: torch.Tensor) -> Tuple[torch.Tensor, Terms]:
    """Error of a predicted pose of view 1 in view 0's frame.

    Args:
        predicted: ``[B, 6]`` axis-angle rotation and translation, the translation in units of the ground truth's
            mean point distance (what ``Regr3D``'s ``avg_dis`` divides by, so the term has no scale).
        world_from_cam: ``[B, 2, 4, 4]``; gt_points: ``[B, 2, H, W, 3]`` in view 0's frame; valid ``[B, 2, H, W]``.

    Returns:
        ``(loss, {"pose_rotation": ..., "pose_translation": ...})``: the Frobenius distance of the rotation
        matrices plus the L2 distance of the scale-free translations.
    """
    check_shape(predicted, "predicted", f"{world_from_cam.shape[0]} 6")
    view0_from_view1 = se3_inverse(world_from_cam[:, 0]) @ world_from_cam[:, 1]
    rotation = axis_angle_to_matrix(predicted[:, :3].float())
    rotation_error = (rotation - view0_from_view1[:, :3, :3].float()).flatten(1).norm(dim=1).mean()
    translation = view0_from_view1[:, :3, 3].float() / mean_distance(gt_points, valid)[:, None].float()
    translation_error = (predicted[:, 3:].float() - translation).norm(dim=1).mean()
    return rotation_error + translation_error, {"pose_rotation": rotation_error.detach(),
                                                "pose_translation": translation_error.detach()}
