"""Occlusion masks from optical flow: forward splatting (range map) and forward-backward consistency.

Convention:
    Flows are ``[B, 2, H, W]`` in pixels with channels (dx, dy); a flow s->t lives on the grid of s and sends
    pixel (x, y) of s to (x + dx, y + dy) in t. See :mod:`geoadapt.conventions`.
"""

from __future__ import annotations

import torch

from geoadapt.checks import check_same_shape, check_shape
from geoadapt.geometry.camera import pixel_grid
from geoadapt.geometry.warp import flow_warp

__all__ = ["splatted_mass", "visibility_from_splatting", "forward_backward_consistency"]


def splatted_mass(flow: torch.Tensor) -> torch.Tensor:
    """Forward-splat unit mass from every pixel to where the flow sends it (bilinear), the "range map".

    Args:
        flow: ``[B, 2, H, W]`` flow s->t on the grid of s.

    Returns:
        ``[B, H, W]`` mass received by each pixel of t (about 1 where one pixel of s lands, 0 where none).
        Not differentiable (the result feeds masks).
    """
    dims = check_shape(flow, "flow", "B 2 H W")
    batch, height, width = dims["B"], dims["H"], dims["W"]
    with torch.no_grad():
        target = pixel_grid(height, width, device=flow.device, dtype=flow.dtype) + flow.permute(0, 2, 3, 1)
        target = target.reshape(batch, -1, 2)
        corner = target.floor()
        frac = target - corner
        mass = flow.new_zeros(batch, height * width)
        for step_u in (0, 1):
            for step_v in (0, 1):
                u = corner[..., 0] + step_u
                v = corner[..., 1] + step_v
                weight_u = frac[..., 0] if step_u else 1 - frac[..., 0]
                weight_v = frac[..., 1] if step_v else 1 - frac[..., 1]
                inside = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
                index = torch.where(inside, v * width + u, torch.zeros_like(u)).long()
                mass.scatter_add_(1, index, torch.where(inside, weight_u * weight_v, torch.zeros_like(u)))
    return mass.reshape(batch, height, width)


def visibility_from_splatting(flow: torch.Tensor, threshold: float = 0.95) -> torch.Tensor:
    """Which pixels of t are visible in s, given the flow s->t: those that receive splatted mass > ``threshold``.

    This is the range-map occlusion mask of ColonAdapter / AF-SfMLearner (threshold 0.95).

    Args:
        flow: ``[B, 2, H, W]`` flow s->t on the grid of s.
        threshold: least received mass of a visible pixel.

    Returns:
        ``[B, H, W]`` bool on the grid of t.
    """
    return splatted_mass(flow) > threshold


def forward_backward_consistency(flow_fw: torch.Tensor, flow_bw: torch.Tensor, alpha: float = 0.01,
                                 beta: float = 0.5) -> torch.Tensor:
    """Forward-backward flow consistency (Meister et al., UnFlow), on the grid of ``flow_fw``.

    With ``b`` the backward flow sampled where the forward flow lands, a pixel is consistent when
    ``|f + b|^2 < alpha (|f|^2 + |b|^2) + beta`` and the forward flow lands inside the image.

    Args:
        flow_fw: ``[B, 2, H, W]`` flow s->t on the grid of s.
        flow_bw: ``[B, 2, H, W]`` flow t->s on the grid of t.
        alpha: threshold growing with the flow magnitude.
        beta: constant threshold, in squared pixels.

    Returns:
        ``[B, H, W]`` bool, True where consistent (not occluded). Its complement is the occlusion mask
        (ARFlow's ``get_occu_mask_bidirection``).
    """
    check_shape(flow_fw, "flow_fw", "B 2 H W")
    check_same_shape(flow_fw, flow_bw, "flow_fw", "flow_bw")
    backward_at_target, inside = flow_warp(flow_bw, flow_fw, padding_mode="zeros")
    round_trip = (flow_fw + backward_at_target).square().sum(1)
    magnitude = flow_fw.square().sum(1) + backward_at_target.square().sum(1)
    return (round_trip < alpha * magnitude + beta) & inside
