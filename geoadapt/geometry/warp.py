"""Backward warping of images by depth and pose, or by optical flow (bilinear sampling).

Convention:
    Pixel (u, v) = (column, row) on the integer grid; pixel centres are sampled exactly (``align_corners=True``
    semantics). ``src_from_dst`` maps points of the destination camera (the image being synthesised) to the source
    camera (the image being sampled). See :mod:`geoadapt.conventions`.
"""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F

from geoadapt.checks import check_choice, check_shape
from geoadapt.geometry.camera import depth_to_points, pixel_grid, project, transform_points

__all__ = ["sample_pixels", "inverse_warp", "flow_warp", "rigid_flow", "PADDING_MODES"]

PADDING_MODES = ("zeros", "border", "reflection")

# Rounding puts re-projected border pixels a hair outside the image (e.g. u = W - 1 + 2e-6 in float32);
# they still count as inside.
_INSIDE_SLACK = 1e-3


def sample_pixels(image: torch.Tensor, uv: torch.Tensor,
                  padding_mode: str = "border") -> Tuple[torch.Tensor, torch.Tensor]:
    """Bilinearly sample ``image`` at pixel coordinates.

    Args:
        image: ``[B, C, H, W]`` the image to sample.
        uv: ``[B, H', W', 2]`` pixel coordinates (u = column, v = row) into ``image``.
        padding_mode: ``grid_sample``'s treatment of samples outside the image: zeros, border or reflection.

    Returns:
        ``(sampled [B, C, H', W'], inside [B, H', W'] bool)``: ``inside`` is True where ``uv`` is finite and lies
        within ``[0, W-1] x [0, H-1]`` (up to 1e-3 pixel).
    """
    dims = check_shape(image, "image", "B C H W")
    check_shape(uv, "uv", "B * * 2", dims)
    check_choice(padding_mode, "padding_mode", PADDING_MODES)
    height, width = dims["H"], dims["W"]
    scale = uv.new_tensor([max(width - 1, 1), max(height - 1, 1)])
    # Non-finite coordinates (points at z = 0) make grid_sample's CPU backward read out of bounds and crash the
    # process (torch 2.14); they are outside the image (``inside`` False), so any outside value will do.
    grid = (2 * uv / scale - 1).nan_to_num(nan=-2.0, posinf=2.0, neginf=-2.0)
    sampled = F.grid_sample(image, grid.to(image.dtype), mode="bilinear", padding_mode=padding_mode,
                            align_corners=True)
    return sampled, _inside(uv, height, width)


def _inside(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """``[B, H', W']`` bool: pixel coordinates ``uv [B, H', W', 2]`` within the image (up to 1e-3 pixel)."""
    u, v = uv.unbind(-1)
    low, high_u, high_v = -_INSIDE_SLACK, width - 1 + _INSIDE_SLACK, height - 1 + _INSIDE_SLACK
    return (u >= low) & (u <= high_u) & (v >= low) & (v <= high_v)


def inverse_warp(image_src: torch.Tensor, depth_dst: torch.Tensor, K: torch.Tensor, src_from_dst: torch.Tensor,
                 padding_mode: str = "border") -> Tuple[torch.Tensor, torch.Tensor]:
    """Synthesise the destination view by sampling the source image where each destination pixel projects.

    Both views share the intrinsics ``K``. Each destination pixel is back-projected with ``depth_dst``, moved into
    the source camera by ``src_from_dst`` and projected.

    Args:
        image_src: ``[B, C, H, W]`` source image.
        depth_dst: ``[B, H, W]`` z-depth of the destination view.
        K: ``[B, 3, 3]`` intrinsics of both views.
        src_from_dst: ``[B, 4, 4]`` destination-camera to source-camera transform.
        padding_mode: ``grid_sample``'s padding: zeros, border or reflection.

    Returns:
        ``(warped [B, C, H, W], valid [B, H, W] bool)``: valid where the depth is positive, the point lies in front
        of the source camera and projects inside the source image.
    """
    dims = check_shape(image_src, "image_src", "B C H W")
    check_shape(depth_dst, "depth_dst", "B H W", dims)
    check_shape(K, "K", "B 3 3", dims)
    check_shape(src_from_dst, "src_from_dst", "B 4 4", dims)
    points_src = transform_points(src_from_dst, depth_to_points(depth_dst, K))
    uv, z = project(points_src, K)
    warped, inside = sample_pixels(image_src, uv, padding_mode)
    return warped, inside & (z > 0) & (depth_dst > 0)


def flow_warp(image_src: torch.Tensor, flow: torch.Tensor,
              padding_mode: str = "border") -> Tuple[torch.Tensor, torch.Tensor]:
    """Backward-warp ``image_src`` by a dense flow: ``warped[y, x] = image_src[y + dy, x + dx]`` (bilinear).

    Args:
        image_src: ``[B, C, H, W]`` image to sample.
        flow: ``[B, 2, H', W']`` flow in pixels, channels (dx, dy), defined on the output grid.
        padding_mode: ``grid_sample``'s padding: zeros, border or reflection.

    Returns:
        ``(warped [B, C, H', W'], valid [B, H', W'] bool)``: valid where the flow lands inside ``image_src``.
    """
    dims = check_shape(image_src, "image_src", "B C H W")
    check_shape(flow, "flow", "B 2 * *", {"B": dims["B"]})
    height, width = flow.shape[-2:]
    uv = pixel_grid(height, width, device=flow.device, dtype=flow.dtype) + flow.permute(0, 2, 3, 1)
    return sample_pixels(image_src, uv, padding_mode)


def rigid_flow(depth_dst: torch.Tensor, K: torch.Tensor, src_from_dst: torch.Tensor
               ) -> Tuple[torch.Tensor, torch.Tensor]:
    """The optical flow that a static scene of depth ``depth_dst`` and the camera motion ``src_from_dst`` induce:
    on the destination grid into the source, so that ``flow_warp(image_src, flow)`` equals
    ``inverse_warp(image_src, depth_dst, K, src_from_dst)``.

    Args:
        depth_dst: ``[B, H, W]`` z-depth of the destination view.
        K: ``[B, 3, 3]`` intrinsics of both views.
        src_from_dst: ``[B, 4, 4]`` destination-camera to source-camera transform.

    Returns:
        ``(flow [B, 2, H, W] in pixels (dx, dy), valid [B, H, W] bool)``: valid where the depth is positive, the
        point lies in front of the source camera and projects inside the source image.
    """
    dims = check_shape(depth_dst, "depth_dst", "B H W")
    check_shape(K, "K", "B 3 3", dims)
    check_shape(src_from_dst, "src_from_dst", "B 4 4", dims)
    uv, z = project(transform_points(src_from_dst, depth_to_points(depth_dst, K)), K)
    height, width = dims["H"], dims["W"]
    flow = uv - pixel_grid(height, width, device=uv.device, dtype=uv.dtype)
    return flow.permute(0, 3, 1, 2), _inside(uv, height, width) & (z > 0) & (depth_dst > 0)
