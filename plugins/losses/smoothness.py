"""Edge-aware smoothness terms: of depth (mean-normalised), of optical flow, and of the appearance change."""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F
from kornia.losses import inverse_depth_smoothness_loss

from geoadapt.checks import check_shape
from geoadapt.registry import LOSSES

from .common import LossModule, Terms

__all__ = [
    "edge_aware_smoothness",
    "depth_smoothness_loss",
    "appearance_smoothness",
    "DepthSmoothnessLoss",
]


def edge_aware_smoothness(values: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Mean ``|d values| * exp(-mean_c |d image|)`` over x and y (Monodepth2's smoothness; kornia computes it).

    Args:
        values: ``[B, C, H, W]`` a field (depth, flow, ...); image: ``[B, 3, H, W]`` the guide.
    """
    return inverse_depth_smoothness_loss(values, image.to(values.dtype))


def depth_smoothness_loss(depth: torch.Tensor, image: torch.Tensor, *, scale: int = 0) -> Tuple[torch.Tensor, Terms]:
    """Edge-aware smoothness of the mean-normalised depth at ``1/2^scale`` resolution, divided by ``2^scale``.

    As the official code (which smooths the normalised depth, not the disparity): depth and image are resized
    (bilinear / area) to the scale, depth is divided by its per-image mean, and the result is weighted 1/2^scale.

    Args:
        depth: ``[B, H, W]``; image: ``[B, 3, H, W]``.
        scale: the pyramid level.
    """
    dims = check_shape(depth, "depth", "B H W")
    check_shape(image, "image", "B 3 H W", dims)
    size = (max(1, dims["H"] >> scale), max(1, dims["W"] >> scale))
    depth = depth.unsqueeze(1)
    if scale:
        depth = F.interpolate(depth, size=size, mode="bilinear", align_corners=False)
        image = F.interpolate(image, size=size, mode="area")
    normalised = depth / (depth.mean(dim=(2, 3), keepdim=True) + 1e-7)
    loss = edge_aware_smoothness(normalised, image) / (2 ** scale)
    return loss, {"depth_smoothness": loss.detach()}


def appearance_smoothness(appearance: torch.Tensor, target: torch.Tensor, registered: torch.Tensor,
                          mask: torch.Tensor) -> torch.Tensor:
    """Smoothness of the appearance change, relaxed where the registration residual has edges (AF-SfMLearner).

    Per direction: mean_c |d appearance| * exp(-mean_c |d (target - registered)|), summed over the visible pixels
    and divided by their count; x and y added.

    Args:
        appearance: ``[B, 3, H, W]``; target, registered: ``[B, 3, H, W]``; mask: ``[B, H, W]`` visibility.
    """
    residual = (target - registered).detach()
    mask = mask.unsqueeze(1).to(appearance.dtype)
    total = appearance.new_zeros(())
    for dim in (3, 2):
        length = appearance.shape[dim] - 1
        grad = appearance.diff(dim=dim).abs().mean(dim=1, keepdim=True)
        edges = residual.diff(dim=dim).abs().mean(dim=1, keepdim=True)
        weight = mask.narrow(dim, 1, length)
        total = total + (grad * torch.exp(-edges) * weight).sum() / weight.sum().clamp(min=1.0)
    return total


@LOSSES.register("depth_smoothness")
class DepthSmoothnessLoss(LossModule):
    """Module twin of :func:`depth_smoothness_loss`."""

    function = staticmethod(depth_smoothness_loss)
