"""Direct photometric alignment: refine a relative pose (and optionally the focal length) by minimising the
photometric error of a warp.

A pose net trained from a random init learns the motion slowly, far too slowly for a run of a few hundred steps;
a few gradient steps on the pose alone, the depth and intrinsics held fixed, give each pair the pose its current
depth explains best. Coarse to fine, as direct visual odometry does, so that motions of several pixels are found
from an initial pose near the identity. A backbone pretrained on narrower fields of view can misjudge the focal
by a factor of two; fitting one focal factor per camera along with the poses calibrates the warps from the video
itself.
"""

from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import torch
import torch.nn.functional as F

from geoadapt.checks import check_in_range, check_shape
from geoadapt.geometry import axis_angle_to_matrix, inverse_warp, se3_from_rotation_translation
from geoadapt.plugins.losses.photometric import photometric_error

__all__ = ["resize_intrinsics", "Alignment", "align_pose_photometric"]


def resize_intrinsics(K: torch.Tensor, size: Sequence[int], new_size: Sequence[int]) -> torch.Tensor:
    """``[B, 3, 3]`` intrinsics of an image resized from ``size`` (H, W) to ``new_size`` with corner-aligned
    resampling (``align_corners=True``: pixel centres at integers, the first and last ones kept)."""
    check_shape(K, "K", "B 3 3")
    height, width = size
    new_height, new_width = new_size
    scale_u = (new_width - 1) / max(width - 1, 1)
    scale_v = (new_height - 1) / max(height - 1, 1)
    resized = K.clone()
    resized[:, 0] = K[:, 0] * scale_u
    resized[:, 1] = K[:, 1] * scale_v
    return resized


class Alignment(NamedTuple):
    """What :func:`align_pose_photometric` fits: ``source_from_target [B, 4, 4]`` and the intrinsics ``K [B, 3, 3]``
    (the given ones unless the focal was fitted too)."""

    source_from_target: torch.Tensor
    K: torch.Tensor


def align_pose_photometric(target: torch.Tensor, source: torch.Tensor, depth: torch.Tensor, K: torch.Tensor,
                           initial: torch.Tensor, *, steps: Sequence[int] = (30, 15), lr: float = 0.01,
                           alpha: float = 0.85, mask: Optional[torch.Tensor] = None,
                           focal_groups: Optional[torch.Tensor] = None) -> Alignment:
    """Refine ``source_from_target`` (and optionally the focal) so that ``target`` is best reconstructed from
    ``source`` through ``depth``.

    The correction ``exp(delta)`` (axis-angle and translation, from zero) left-multiplies ``initial`` and is fitted
    with Adam on the per-sample masked mean of the photometric error (:func:`photometric_error`), one level per
    entry of ``steps``: coarsest first, each level half the size of the next, the last at full resolution. With
    ``focal_groups``, a factor on the focal length (fx and fy alike, principal point kept) is fitted as well, one
    per group: the frames of one camera share it. Rotation makes the focal observable; roll about the optical axis
    alone does not.

    Args:
        target, source: ``[B, 3, H, W]`` images in [0, 1].
        depth: ``[B, H, W]`` the target's z-depth (positive where valid).
        K: ``[B, 3, 3]`` intrinsics of both frames (the starting ones when the focal is fitted).
        initial: ``[B, 4, 4]`` the starting ``source_from_target`` (e.g. the pose net's).
        steps: Adam steps per level, coarsest first (``len(steps)`` levels).
        lr: Adam's learning rate, in radians, depth units and log-focal per step.
        alpha: SSIM share of the photometric error.
        mask: ``[B, H, W]`` optional pixels to use (e.g. valid depth).
        focal_groups: ``[B]`` integer camera ids in 0..G-1; None keeps ``K`` fixed.

    Returns:
        an :class:`Alignment`, detached: the inputs get no gradient from this fit.
    """
    dims = check_shape(target, "target", "B 3 H W")
    check_shape(source, "source", "B 3 H W", dims)
    check_shape(depth, "depth", "B H W", dims)
    check_shape(K, "K", "B 3 3", dims)
    check_shape(initial, "initial", "B 4 4", dims)
    if mask is not None:
        check_shape(mask, "mask", "B H W", dims)
    if focal_groups is not None:
        check_shape(focal_groups, "focal_groups", "B", dims)
        if focal_groups.dtype.is_floating_point or bool((focal_groups < 0).any()):
            raise ValueError(f"focal_groups must hold non-negative integer camera ids, got {focal_groups.tolist()}")
    if len(steps) == 0:
        raise ValueError("steps must name at least one level, e.g. (30, 15)")
    for index, count in enumerate(steps):
        check_in_range(count, f"steps[{index}]", 0)
    check_in_range(lr, "lr", 0.0, low_inclusive=False)
    size = (dims["H"], dims["W"])
    target, source, depth, K, initial = (t.detach().float() for t in (target, source, depth, K, initial))
    valid = depth > 0 if mask is None else (depth > 0) & mask.bool()
    delta = torch.zeros(dims["B"], 6, device=target.device, requires_grad=True)
    groups = torch.zeros(dims["B"], dtype=torch.long, device=target.device) if focal_groups is None \
        else focal_groups.to(target.device).long()
    log_focal = torch.zeros(int(groups.max()) + 1, device=target.device, requires_grad=focal_groups is not None)
    optimiser = torch.optim.Adam([delta, log_focal] if focal_groups is not None else [delta], lr=lr)
    with torch.enable_grad():
        for level, count in enumerate(steps):
            factor = 2 ** (len(steps) - 1 - level)
            level_size = (max(size[0] // factor, 2), max(size[1] // factor, 2))
            images = [_resize(image, level_size) for image in (target, source)]
            level_depth = _resize(depth[:, None], level_size)[:, 0]
            level_valid = _resize(valid[:, None].float(), level_size)[:, 0] > 0.999  # no pixel mixing invalid depth
            for _ in range(count):
                level_K = resize_intrinsics(_scale_focal(K, log_focal[groups]), size, level_size)
                warped, inside = inverse_warp(images[1], level_depth, level_K, _corrected(delta, initial))
                error = photometric_error(warped, images[0], alpha=alpha)
                used = inside & level_valid
                per_sample = (torch.where(used, error, torch.zeros_like(error)).sum(dim=(1, 2))
                              / used.sum(dim=(1, 2)).clamp(min=1))
                optimiser.zero_grad()
                per_sample.sum().backward()  # each sample's correction sees only its own error
                optimiser.step()
    return Alignment(_corrected(delta.detach(), initial), _scale_focal(K, log_focal.detach()[groups]))


def _scale_focal(K: torch.Tensor, log_factor: torch.Tensor) -> torch.Tensor:
    factor = log_factor.exp()
    scaled = K.clone()
    scaled[:, 0, 0] = K[:, 0, 0] * factor
    scaled[:, 1, 1] = K[:, 1, 1] * factor
    return scaled


def _corrected(delta: torch.Tensor, initial: torch.Tensor) -> torch.Tensor:
    return se3_from_rotation_translation(axis_angle_to_matrix(delta[:, :3]), delta[:, 3:]) @ initial


def _resize(image: torch.Tensor, size: Sequence[int]) -> torch.Tensor:
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    return F.interpolate(image, size=tuple(size), mode="bilinear", align_corners=True)
