"""Pinhole camera: pixel grid, intrinsics, back-projection, projection and rigid transforms of points.

Convention:
    OpenCV axes (x right, y down, z forward); pixel (u, v) = (column, row) on the integer grid (no +0.5);
    the default principal point is (W/2, H/2); depth is z. Transforms are named ``a_from_b``
    (see :mod:`geoadapt.conventions`).
"""

from __future__ import annotations

from typing import Optional, Tuple

import kornia
import torch

from geoadapt.checks import check_shape
from geoadapt.geometry._shapes import check_batched

__all__ = [
    "pixel_grid",
    "intrinsics_from_focal",
    "default_principal_point",
    "depth_to_points",
    "points_to_depth",
    "project",
    "transform_points",
]

# Smallest |z| a projection divides by; points closer to the camera plane are reported invalid by callers.
PROJECTION_EPS = 1e-8


def pixel_grid(height: int, width: int, *, device: Optional[torch.device] = None,
               dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The integer pixel coordinates of an image.

    Args:
        height: H, number of rows.
        width: W, number of columns.
        device: device of the result.
        dtype: dtype of the result.

    Returns:
        ``[H, W, 2]``: ``grid[v, u] = (u, v)`` (column, row).
    """
    grid = kornia.geometry.create_meshgrid(height, width, normalized_coordinates=False, device=device, dtype=dtype)
    return grid[0]


def default_principal_point(batch: int, height: int, width: int, *, device: Optional[torch.device] = None,
                            dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The image centre (W/2, H/2) repeated over the batch: ``[B, 2]``."""
    return torch.tensor([width / 2, height / 2], device=device, dtype=dtype).expand(batch, 2)


def intrinsics_from_focal(focal: torch.Tensor, height: int, width: int,
                          pp: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Pinhole intrinsics with square pixels (fx = fy = focal).

    Args:
        focal: ``[B]`` focal lengths in pixels.
        height: image height H (used for the default principal point).
        width: image width W (used for the default principal point).
        pp: ``[B, 2]`` principal point (cx, cy); default (W/2, H/2).

    Returns:
        ``K [B, 3, 3]``; differentiable in ``focal`` and ``pp``.
    """
    dims = check_shape(focal, "focal", "B")
    if pp is None:
        pp = default_principal_point(dims["B"], height, width, device=focal.device, dtype=focal.dtype)
    check_shape(pp, "pp", "B 2", dims)
    zero, one = torch.zeros_like(focal), torch.ones_like(focal)
    rows = [focal, zero, pp[:, 0], zero, focal, pp[:, 1], zero, zero, one]
    return torch.stack(rows, dim=-1).reshape(-1, 3, 3)


def depth_to_points(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Back-project a depth map to 3D points in the camera frame (unprojection).

    Args:
        depth: ``[B, H, W]`` z-depth.
        K: ``[B, 3, 3]`` pinhole intrinsics.

    Returns:
        ``[B, H, W, 3]`` points ``depth * K^-1 (u, v, 1)``.
    """
    dims = check_shape(depth, "depth", "B H W")
    check_shape(K, "K", "B 3 3", dims)
    return kornia.geometry.depth.depth_to_3d_v2(depth, K)


def points_to_depth(points: torch.Tensor) -> torch.Tensor:
    """The z-depth of camera-frame points: ``[..., 3] -> [...]``."""
    check_shape(points, "points", "... 3")
    return points[..., 2]


def project(points: torch.Tensor, K: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points to pixels.

    Args:
        points: ``[B, ..., 3]`` points in the camera frame.
        K: ``[B, 3, 3]`` pinhole intrinsics.

    Returns:
        ``(uv [B, ..., 2], z [B, ...])``. ``uv`` divides by z with its magnitude kept at least
        ``PROJECTION_EPS`` (sign preserved); callers should treat ``z <= 0`` as invalid.
    """
    dims = check_batched(points, "points", 3)
    check_shape(K, "K", "B 3 3", dims)
    batch = points.shape[0]
    flat = points.reshape(batch, -1, 3)
    homogeneous = flat @ K.transpose(-1, -2)
    z = flat[..., 2]
    safe_z = torch.where(z >= 0, z.clamp(min=PROJECTION_EPS), z.clamp(max=-PROJECTION_EPS))
    uv = homogeneous[..., :2] / safe_z[..., None]
    return uv.reshape(*points.shape[:-1], 2), z.reshape(points.shape[:-1])


def transform_points(a_from_b: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
    """Apply a rigid (or similarity) transform to points.

    Args:
        a_from_b: ``[B, 4, 4]`` transform from frame b to frame a.
        points_b: ``[B, ..., 3]`` points in frame b.

    Returns:
        ``[B, ..., 3]`` the same points in frame a.
    """
    dims = check_batched(points_b, "points_b", 3)
    check_shape(a_from_b, "a_from_b", "B 4 4", dims)
    batch = points_b.shape[0]
    flat = points_b.reshape(batch, -1, 3)
    moved = flat @ a_from_b[:, :3, :3].transpose(-1, -2) + a_from_b[:, None, :3, 3]
    return moved.reshape(points_b.shape)
