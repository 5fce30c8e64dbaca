"""Depth-map unprojection and point projection with VGGT's conventions (torch).

The pixel grid is the integer index (u = column, v = row) with no half-pixel offset:
``x = (u - cx) d / fx``, ``y = (v - cy) d / fy``, ``z = d``; a pixel is valid where ``d > eps``.
"""

from __future__ import annotations

from typing import Tuple

import torch

from .pose_encoding import closed_form_inverse_se3

__all__ = ["depth_to_cam_points", "depth_to_world_points", "unproject_depth_map_to_point_map",
           "project_world_points_to_cam"]


def depth_to_cam_points(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """``depth [..., H, W]``, ``intrinsics [..., 3, 3]`` (zero skew) -> camera points ``[..., H, W, 3]``."""
    height, width = depth.shape[-2:]
    v, u = torch.meshgrid(torch.arange(height, device=depth.device, dtype=depth.dtype),
                          torch.arange(width, device=depth.device, dtype=depth.dtype), indexing="ij")
    fx, fy = intrinsics[..., 0, 0, None, None], intrinsics[..., 1, 1, None, None]
    cx, cy = intrinsics[..., 0, 2, None, None], intrinsics[..., 1, 2, None, None]
    return torch.stack(((u - cx) * depth / fx, (v - cy) * depth / fy, depth), dim=-1)


def depth_to_world_points(depth: torch.Tensor, cam_from_world: torch.Tensor, intrinsics: torch.Tensor,
                          eps: float = 1e-8) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``depth [..., H, W]``, extrinsics ``[..., 3, 4]``, intrinsics ``[..., 3, 3]`` ->
    (world points ``[..., H, W, 3]``, camera points ``[..., H, W, 3]``, valid mask ``[..., H, W]``)."""
    cam_points = depth_to_cam_points(depth, intrinsics)
    world_from_cam = closed_form_inverse_se3(cam_from_world)
    rotation = world_from_cam[..., None, None, :3, :3]
    translation = world_from_cam[..., None, None, :3, 3]
    world_points = (rotation @ cam_points.to(rotation.dtype)[..., None])[..., 0] + translation
    return world_points, cam_points, depth > eps


def unproject_depth_map_to_point_map(depth: torch.Tensor, cam_from_world: torch.Tensor,
                                     intrinsics: torch.Tensor) -> torch.Tensor:
    """``depth [S, H, W]`` or ``[S, H, W, 1]`` with ``[S, 3, 4]`` / ``[S, 3, 3]`` cameras -> ``[S, H, W, 3]``."""
    if depth.dim() == 4:
        depth = depth.squeeze(-1)
    return depth_to_world_points(depth, cam_from_world, intrinsics)[0]


def project_world_points_to_cam(world_points: torch.Tensor, cam_from_world: torch.Tensor,
                                intrinsics: torch.Tensor, default: float = 0.0
                                ) -> Tuple[torch.Tensor, torch.Tensor]:
    """``world_points [P, 3]`` into ``B`` cameras (``[B, 3, 4]``, ``[B, 3, 3]``, no distortion) ->
    (image points ``[B, P, 2]`` with NaNs replaced by ``default``, camera points ``[B, 3, P]``)."""
    homogeneous = torch.cat([world_points, torch.ones_like(world_points[..., :1])], dim=1)
    cam_points = cam_from_world @ homogeneous.T
    normalized = cam_points / cam_points[:, 2:3]
    pixels = (intrinsics @ torch.cat([normalized[:, :2], torch.ones_like(normalized[:, :1])], dim=1))[:, :2]
    return torch.nan_to_num(pixels, nan=default).transpose(1, 2), cam_points
