"""Relative camera pose from a pair model's point maps (chaining the poses of consecutive pairs:
:mod:`geoadapt.predict.chaining`).

Convention: :mod:`geoadapt.conventions`. For a pair (s, t) the forward pass gives X^(s;s) and X^(t;s) in frame s, the
reverse pass X^(t;t) and X^(s;t) in frame t. Each pass has its own unknown scale; the poses returned here are in
the scale of the forward pass, so consecutive pairs can be chained once their scales are linked
(:func:`geoadapt.predict.chaining.chain_pair_poses`).
"""

from __future__ import annotations

import logging
import math
from typing import Optional, Tuple

import torch

from ..checks import check_choice, check_shape
from ..geometry import (estimate_focal, pnp_ransac, pnp_ransac_correspondences, relative_pose_from_points,
                        se3_inverse, transform_points)
from ..output import GeometryOutput

__all__ = ["POSE_METHODS", "relative_pose_from_pair", "mutual_nearest_neighbours", "match_pixels", "view1_depth"]

logger = logging.getLogger(__name__)

POSE_METHODS = ("procrustes", "pnp", "model", "matching")
"""``procrustes`` (the default): confidence-weighted similarity Procrustes between the two passes' point maps of
the same pixels; deterministic, uses every pixel, needs the reverse pass. ``pnp``: PnP-RANSAC of the forward pass's
X^(t;s) against the pixels of view t, with the focal estimated from X^(s;s) (a shared camera); needs no reverse
pass but samples at random (OpenCV's RANSAC is seeded through ``cv2.setRNGSeed``). ``model``: the backbone's own
``world_from_cam`` (π³, VGGT), no fitting at all. ``matching``: mutual nearest neighbours of the backbone's
descriptors (``extras["desc"]``, MASt3R) between the two views, then PnP-RANSAC of view s's points X^(s;s) at the
matched pixels of s against the matched pixels of t (focal from X^(s;s)). A pair that PnP has no answer for (a
focal that is not positive, too few points or matches, no pose found) gets the identity, with a warning in the log."""

MATCH_SUBSAMPLE = 8
"""``matching`` takes view s's descriptors on a grid of this step (pixels), as MASt3R's fast matcher does."""


def relative_pose_from_pair(forward: GeometryOutput, reverse: Optional[GeometryOutput] = None,
                            method: str = "procrustes") -> Tuple[torch.Tensor, torch.Tensor]:
    """The pose of view 1 relative to view 0 from the point maps of a pair.

    Args:
        forward: the pass on (view 0, view 1): points ``[B, 2, H, W, 3]`` in view 0's frame, conf ``[B, 2, H, W]``.
        reverse: the pass on (view 1, view 0), points in view 1's frame; required by ``procrustes``.
        method: one of :data:`POSE_METHODS`.

    Returns:
        ``(cam1_from_cam0 [B, 4, 4], reverse_scale [B])``: the rigid motion in the forward pass's scale, and the
        factor s with reverse-pass points ~= s * (forward-pass points moved into frame 1); 1 for the other methods.
    """
    check_choice(method, "method", POSE_METHODS)
    dims = check_shape(forward.points, "forward.points", "B 2 H W 3")
    ones = torch.ones(dims["B"], dtype=forward.points.dtype, device=forward.points.device)
    if method == "procrustes":
        return _procrustes_pose(forward, reverse, dims)
    if method == "model":
        if forward.world_from_cam is None:
            raise ValueError("method='model' needs a backbone that predicts poses (GeometryOutput.world_from_cam: "
                             "π³, VGGT); use 'procrustes' or 'pnp'")
        return se3_inverse(forward.world_from_cam[:, 1].double()).to(forward.points.dtype), ones
    if method == "matching" and "desc" not in forward.extras:
        raise ValueError("method='matching' needs a backbone with descriptors (GeometryOutput.extras['desc']: "
                         "MASt3R); use 'procrustes' or 'pnp'")
    focal = estimate_focal(forward.points[:, 0])
    poses = []
    for b in range(dims["B"]):
        if method == "pnp":
            confident = forward.conf[b, 1] >= forward.conf[b, 1].median()
            pose = _pnp_or_no_motion(lambda: pnp_ransac(forward.points[b, 1].detach().cpu(), float(focal[b]),
                                                        mask=confident.cpu()), float(focal[b]), b)
        else:
            pose = _pnp_or_no_motion(lambda: _matched_pnp(forward, b, float(focal[b])), float(focal[b]), b)
        poses.append(pose.to(forward.points.dtype))
    return torch.stack(poses).to(forward.points.device), ones


def _procrustes_pose(forward: GeometryOutput, reverse: Optional[GeometryOutput],
                     dims: dict) -> Tuple[torch.Tensor, torch.Tensor]:
    if reverse is None:
        raise ValueError("method='procrustes' needs the reverse pass (view 1, view 0); pass reverse= or use "
                         "method='pnp'")
    check_shape(reverse.points, "reverse.points", "B 2 H W 3", dict(dims))
    # The same pixels seen in both frames: view 1's pixels (X^(1;0) vs X^(1;1)) and view 0's (X^(0;0) vs X^(0;1)).
    in_frame0 = torch.cat([forward.points[:, 1], forward.points[:, 0]], dim=1)
    in_frame1 = torch.cat([reverse.points[:, 0], reverse.points[:, 1]], dim=1)
    weights = torch.cat([forward.conf[:, 1] * reverse.conf[:, 0], forward.conf[:, 0] * reverse.conf[:, 1]], dim=1)
    similarity = relative_pose_from_points(in_frame0, in_frame1, weights, with_scale=True)
    scale = similarity[:, :3, :3].det().clamp_min(1e-12) ** (1.0 / 3.0)
    pose = similarity.clone()
    pose[:, :3, :3] = similarity[:, :3, :3] / scale[:, None, None]
    pose[:, :3, 3] = similarity[:, :3, 3] / scale[:, None]
    return pose, scale


def mutual_nearest_neighbours(desc0: torch.Tensor, desc1: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """Indices ``(i [M], j [M])`` with ``desc1[j]`` the best match of ``desc0[i]`` and the other way round.

    Args:
        desc0, desc1: ``[N0, D]`` and ``[N1, D]`` descriptors (similarity = dot product; unit vectors: cosine).
    """
    similarity = desc0 @ desc1.T
    best1 = similarity.argmax(dim=1)
    best0 = similarity.argmax(dim=0)
    mutual = best0[best1] == torch.arange(len(desc0), device=desc0.device)
    return mutual.nonzero()[:, 0], best1[mutual]


def match_pixels(desc0: torch.Tensor, desc1: torch.Tensor,
                 subsample: int = MATCH_SUBSAMPLE) -> Tuple[torch.Tensor, torch.Tensor]:
    """Mutual-nearest-neighbour matches between two descriptor maps ``[H, W, D]``: ``(pixels0, pixels1)``, each
    ``[M, 2]`` long (u, v); view 0 on a ``subsample`` grid, view 1 at every pixel."""
    height, width, _ = desc0.shape
    rows = torch.arange(subsample // 2, height, subsample, device=desc0.device)
    cols = torch.arange(subsample // 2, width, subsample, device=desc0.device)
    grid = torch.cartesian_prod(rows, cols)  # (v, u)
    i, j = mutual_nearest_neighbours(desc0[grid[:, 0], grid[:, 1]].float(), desc1.reshape(-1, desc1.shape[-1]).float())
    pixels0 = grid[i].flip(-1)
    pixels1 = torch.stack((j % width, j // width), dim=-1)
    return pixels0, pixels1


def _matched_pnp(forward: GeometryOutput, index: int, focal: float) -> torch.Tensor:
    """``cam1_from_cam0`` of pair ``index`` from descriptor matches and PnP-RANSAC (see :data:`POSE_METHODS`)."""
    desc = forward.extras["desc"][index].detach()
    pixels0, pixels1 = match_pixels(desc[0], desc[1])
    points0 = forward.points[index, 0].detach()[pixels0[:, 1], pixels0[:, 0]]
    height, width = desc.shape[1:3]
    finite = torch.isfinite(points0).all(-1)
    pose, _ = pnp_ransac_correspondences(points0[finite].cpu(), pixels1[finite].cpu().double(), focal,
                                         (width / 2, height / 2))
    return pose


def _pnp_or_no_motion(solve, focal: float, index: int) -> torch.Tensor:
    """``solve()`` (a PnP of one pair), or the identity where it has no answer (a degenerate point map, say an
    untrained model's). One pair without a pose must not end a whole evaluation; it is scored as a model that saw no
    motion, and said."""
    reason = None
    if not math.isfinite(focal) or focal <= 0:
        reason = f"the focal estimated from view 0's points is {focal}"
    else:
        try:
            return torch.as_tensor(solve())
        except (ValueError, RuntimeError) as error:
            reason = str(error)
    logger.warning("pair %d of the batch: no PnP pose (%s); using no motion", index, reason)
    return torch.eye(4, dtype=torch.float64)


def view1_depth(forward: GeometryOutput, cam1_from_cam0: torch.Tensor, reverse: Optional[GeometryOutput] = None,
                reverse_scale: Optional[torch.Tensor] = None) -> torch.Tensor:
    """View 1's z-depth in its own frame, in the forward pass's scale (what links consecutive pairs' scales).

    From the reverse pass's X^(1;1) divided by ``reverse_scale`` when given, else from the forward pass's X^(1;0)
    moved into frame 1 by ``cam1_from_cam0``.

    Returns:
        ``[B, H, W]``.
    """
    if reverse is not None and reverse_scale is not None:
        return reverse.points[:, 0, ..., 2] / reverse_scale[:, None, None]
    return transform_points(cam1_from_cam0, forward.points[:, 1])[..., 2]
