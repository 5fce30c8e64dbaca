"""One pass of a model on frame pairs (t, t+1), reduced to what the protocols and ``geoadapt infer`` use."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch

from ..checks import check_choice, check_images
from ..geometry import estimate_focal
from .pair_pose import POSE_METHODS, relative_pose_from_pair, view1_depth

__all__ = ["PairPrediction", "predict_pairs", "view0_depth"]


def view0_depth(points: torch.Tensor) -> torch.Tensor:
    """``points [B, 2, H, W, 3]`` (view 0's frame) -> ``[B, H, W]``: the z of view 0's point map, the paper's depth.

    Every family is measured by it, VGGT too (its separate depth head is not what the paper evaluates), so
    validation during training and ``geoadapt eval`` compare the same quantity.
    """
    return points[:, 0, ..., 2]


@dataclass
class PairPrediction:
    """What a pair model says about view 0 of each pair, at the model's input resolution.

    Attributes:
        points: ``[B, h, w, 3]`` X^(0;0), view 0's points in its own frame.
        depth: ``[B, h, w]`` their z (the paper's depth protocol).
        conf: ``[B, h, w]`` confidence of view 0's points.
        focal: ``[B]`` Weiszfeld focal of X^(0;0) (principal point at the image centre), in input pixels.
        cam1_from_cam0: ``[B, 4, 4]`` relative pose in this pair's scale, when poses were asked for.
        next_depth: ``[B, h, w]`` view 1's depth in its own frame, in this pair's scale (links pair scales).
    """

    points: torch.Tensor
    depth: torch.Tensor
    conf: torch.Tensor
    focal: torch.Tensor
    cam1_from_cam0: Optional[torch.Tensor] = None
    next_depth: Optional[torch.Tensor] = None


@torch.no_grad()
def predict_pairs(model: torch.nn.Module, images: torch.Tensor, *, poses: bool = False,
                  pose_method: str = "procrustes") -> PairPrediction:
    """Run ``model`` on pairs and reduce the output.

    Args:
        model: a pair backbone (``forward`` and ``forward_both_orders`` as in :mod:`geoadapt.backbone_base`).
        images: ``[B, 2, 3, h, w]`` in [0, 1], on the model's device.
        poses: also estimate the relative pose (``procrustes`` runs both orders in one batch).
        pose_method: one of :data:`~geoadapt.predict.pair_pose.POSE_METHODS`.
    """
    check_images(images, "images", views=2)
    check_choice(pose_method, "pose_method", POSE_METHODS)
    reverse = None
    if poses and pose_method == "procrustes":
        forward, reverse = model.forward_both_orders(images)
    else:
        forward = model(images)
    points = forward.points[:, 0].float()
    result = PairPrediction(points=points, depth=view0_depth(forward.points).float(), conf=forward.conf[:, 0].float(),
                            focal=estimate_focal(points))
    if poses:
        forward = forward.detach()
        pose, scale = relative_pose_from_pair(forward, reverse, method=pose_method)
        result.cam1_from_cam0 = pose.float()
        result.next_depth = view1_depth(forward, pose, reverse, scale if reverse is not None else None).float()
    return result
