"""Ground-truth targets of the supervised losses: every view's points in view 0's frame, and the token
correspondences between the two views of a pair."""

from __future__ import annotations

from typing import Any, Dict, List, Tuple

import torch

from geoadapt.checks import check_shape
from geoadapt.geometry import depth_to_points, se3_inverse, transform_points

from .matching import token_correspondences

__all__ = ["ground_truth_points", "pair_correspondences"]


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
