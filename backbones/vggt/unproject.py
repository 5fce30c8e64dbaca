"""Depth-map unprojection and point projection with VGGT's conventions, on top of :mod:`geoadapt.geometry`.

The pixel grid is the integer index (u = column, v = row) with no half-pixel offset:
``x = (u - cx) d / fx``, ``y = (v - cy) d / fy``, ``z = d``; a pixel is valid where ``d > eps``. Cameras are
the official camera-from-world extrinsics ``[R | t]`` (``[..., 3, 4]``).
"""

from __future__ import annotations

from typing import Tuple

import torch

from geoadapt.geometry import depth_to_points, project, se3_from_rotation_translation, transform_points

from .pose_encoding import closed_form_inverse_se3

__all__ = ["depth_to_cam_points", "depth_to_world_points", "unproject_depth_map_to_point_map",
           "project_world_points_to_cam"]


def depth_to_cam_points(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """``depth [..., H, W]``, ``intrinsics [..., 3, 3]`` -> camera points ``[..., H, W, 3]``."""
    height, width = depth.shape[-2:]
    points = depth_to_points(depth.reshape(-1, height, width), intrinsics.reshape(-1, 3, 3).to(depth.dtype))
    return points.reshape(*depth.shape, 3)


def depth_to_world_points(depth: torch.Tensor, cam_from_world: torch.Tensor, intrinsics: torch.Tensor,
                          eps: float = 1e-8) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``depth [..., H, W]``, extrinsics ``[..., 3, 4]``, intrinsics ``[..., 3, 3]`` ->
    (world points ``[..., H, W, 3]``, camera points ``[..., H, W, 3]``, valid mask ``[..., H, W]``)."""
    height, width = depth.shape[-2:]
    cam_points = depth_to_cam_points(depth, intrinsics)
    world_from_cam = closed_form_inverse_se3(cam_from_world).reshape(-1, 4, 4)
    world_points = transform_points(world_from_cam, cam_points.reshape(-1, height, width, 3).to(world_from_cam.dtype))
    return world_points.reshape(cam_points.shape), cam_points, depth > eps


def unproject_depth_map_to_point_map(depth: torch.Tensor, cam_from_world: torch.Tensor,
                                     intrinsics: torch.Tensor) -> torch.Tensor:
    """``depth [S, H, W]`` or ``[S, H, W, 1]`` with ``[S, 3, 4]`` / ``[S, 3, 3]`` cameras -> ``[S, H, W, 3]``."""
    if depth.dim() == 4:
        depth = depth.squeeze(-1)
    return depth_to_world_points(depth, cam_from_world, intrinsics)[0]


def project_world_points_to_cam(world_points: torch.Tensor, cam_from_world: torch.Tensor,
                                intrinsics: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """``world_points [P, 3]`` into ``B`` cameras (``[B, 3, 4]``, ``[B, 3, 3]``, no distortion) ->
    (image points ``[B, P, 2]``, camera points ``[B, 3, P]``, the official layout)."""
    batch = cam_from_world.shape[0]
    cam_from_world = se3_from_rotation_translation(cam_from_world[:, :3, :3], cam_from_world[:, :3, 3])
    cam_points = transform_points(cam_from_world, world_points.expand(batch, -1, -1))
    pixels, _ = project(cam_points, intrinsics.to(cam_points.dtype))
    return pixels, cam_points.transpose(1, 2)
