"""Least-squares alignment of point sets: Umeyama Sim(3), Procrustes SE(3), and poses between point maps.

Convention:
    ``dst ~ s R src + t``: the returned transform maps the frame of ``src`` to the frame of ``dst``
    (``dst_from_src`` in :mod:`geoadapt.conventions` naming).
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch

from geoadapt.checks import check_in_range, check_shape
from geoadapt.geometry._shapes import check_floating

__all__ = ["umeyama", "procrustes", "relative_pose_from_points", "similarity_matrix"]


def umeyama(src: torch.Tensor, dst: torch.Tensor, weights: Optional[torch.Tensor] = None,
            with_scale: bool = True, scale: Optional[torch.Tensor] = None
            ) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Weighted least-squares similarity ``min sum_i w_i |dst_i - (s R src_i + t)|^2`` (Umeyama, 1991).

    The rotation is proper (det R = +1). Differentiable through ``torch.linalg.svd`` (gradients are unstable when
    the cross-covariance has repeated singular values, e.g. collinear points).

    Args:
        src: ``[B, N, 3]`` points to move.
        dst: ``[B, N, 3]`` target points (same order).
        weights: ``[B, N]`` non-negative weights; default all ones. Each batch item needs at least 3
            non-collinear points with positive weight.
        with_scale: estimate s; otherwise s = 1 (rigid).
        scale: ``[B]`` a scale known otherwise, used instead of either (the rotation does not depend on it). The
            least-squares s shrinks towards 0 as the two sets disagree, which compounds along a chain of fits.

    Returns:
        ``(s [B], R [B, 3, 3], t [B, 3])``.
    """
    dims = check_shape(src, "src", "B N 3")
    check_shape(dst, "dst", "B N 3", dims)
    check_floating(src, "src")
    if weights is None:
        weights = torch.ones_like(src[..., 0])
    else:
        check_shape(weights, "weights", "B N", dims)
        weights = weights.to(src.dtype)
    total = weights.sum(-1, keepdim=True)
    if bool((total <= 0).any()):
        raise ValueError("weights must have a positive sum in every batch item, got a batch item with sum "
                         f"{float(total.min())}")
    normalised = (weights / total)[..., None]
    mean_src = (normalised * src).sum(1)
    mean_dst = (normalised * dst).sum(1)
    centred_src = src - mean_src[:, None]
    centred_dst = dst - mean_dst[:, None]
    covariance = (normalised * centred_dst).transpose(-1, -2) @ centred_src
    u, singular, vh = torch.linalg.svd(covariance)
    # Flip the weakest axis when the best orthogonal matrix would be a reflection.
    handedness = torch.sign(torch.det(u) * torch.det(vh)).detach()
    ones = torch.ones_like(handedness)
    reflect = torch.stack([ones, ones, torch.where(handedness == 0, ones, handedness)], dim=-1)
    rotation = u @ torch.diag_embed(reflect) @ vh
    if scale is not None:
        scale = torch.as_tensor(scale, dtype=src.dtype, device=src.device).expand(dims["B"])
    elif with_scale:
        variance_src = (normalised[..., 0] * centred_src.square().sum(-1)).sum(-1)
        scale = (singular * reflect).sum(-1) / variance_src
    else:
        scale = torch.ones_like(total[:, 0])
    translation = mean_dst - scale[:, None] * (rotation @ mean_src[..., None])[..., 0]
    return scale, rotation, translation


def procrustes(src: torch.Tensor, dst: torch.Tensor,
               weights: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, torch.Tensor]:
    """Weighted rigid alignment ``dst ~ R src + t`` (Kabsch): ``(R [B, 3, 3], t [B, 3])``.

    Shapes as :func:`umeyama` (``src, dst [B, N, 3]``, ``weights [B, N]``).
    """
    _, rotation, translation = umeyama(src, dst, weights, with_scale=False)
    return rotation, translation


def similarity_matrix(scale: torch.Tensor, rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """``[B, 4, 4]`` matrix of ``p -> s R p + t`` from ``s [B]``, ``R [B, 3, 3]``, ``t [B, 3]``."""
    dims = check_shape(scale, "scale", "B")
    check_shape(rotation, "rotation", "B 3 3", dims)
    check_shape(translation, "translation", "B 3", dims)
    matrix = torch.eye(4, dtype=rotation.dtype, device=rotation.device).repeat(dims["B"], 1, 1)
    matrix[:, :3, :3] = scale[:, None, None] * rotation
    matrix[:, :3, 3] = translation
    return matrix


def relative_pose_from_points(points_a: torch.Tensor, points_b: torch.Tensor,
                              weights: Optional[torch.Tensor] = None, with_scale: bool = False) -> torch.Tensor:
    """The pose between two point maps of the same pixels, expressed in frames a and b.

    Non-finite points get weight 0.

    Args:
        points_a: ``[B, H, W, 3]`` points in frame a.
        points_b: ``[B, H, W, 3]`` the same points in frame b.
        weights: ``[B, H, W]`` non-negative weights (e.g. confidences); default all ones.
        with_scale: also fit a scale (the result is then a similarity, ``b_from_a[:3, :3] = s R``).

    Returns:
        ``b_from_a [B, 4, 4]`` with ``points_b ~ b_from_a @ points_a``.
    """
    dims = check_shape(points_a, "points_a", "B H W 3")
    check_shape(points_b, "points_b", "B H W 3", dims)
    batch = dims["B"]
    if weights is None:
        weights = torch.ones_like(points_a[..., 0])
    else:
        check_shape(weights, "weights", "B H W", dims)
        check_in_range(float(weights.min()), "weights (minimum)", 0.0)
    finite = torch.isfinite(points_a).all(-1) & torch.isfinite(points_b).all(-1)
    weights = torch.where(finite, weights.to(points_a.dtype), torch.zeros_like(points_a[..., 0]))
    src = torch.where(finite[..., None], points_a, torch.zeros_like(points_a)).reshape(batch, -1, 3)
    dst = torch.where(finite[..., None], points_b, torch.zeros_like(points_b)).reshape(batch, -1, 3)
    scale, rotation, translation = umeyama(src, dst, weights.reshape(batch, -1), with_scale=with_scale)
    return similarity_matrix(scale, rotation, translation)
