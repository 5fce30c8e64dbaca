"""Relative camera pose from a pair model's point maps, and trajectories chained from consecutive pairs.

Convention: :mod:`geoadapt.conventions`. For a pair (s, t) the forward pass gives X^(s;s) and X^(t;s) in frame s, the
reverse pass X^(t;t) and X^(s;t) in frame t. Each pass has its own unknown scale; the poses returned here are in
the scale of the forward pass, so consecutive pairs can be chained once their scales are linked
(:func:`chain_pair_poses`).
"""

from __future__ import annotations

import logging
import math
from typing import List, Optional, Sequence, Tuple

import torch

from ..checks import check_choice, check_shape
from ..geometry import estimate_focal, pnp_ransac, relative_pose_from_points, se3_inverse, transform_points
from ..output import GeometryOutput

__all__ = ["POSE_METHODS", "relative_pose_from_pair", "view1_depth", "pair_scales", "chain_pair_poses"]

logger = logging.getLogger(__name__)

POSE_METHODS = ("procrustes", "pnp")
"""``procrustes`` (the default): confidence-weighted similarity Procrustes between the two passes' point maps of
the same pixels; deterministic, uses every pixel, needs the reverse pass. ``pnp``: PnP-RANSAC of the forward pass's
X^(t;s) against the pixels of view t, with the focal estimated from X^(s;s) (a shared camera); needs no reverse
pass but samples at random (OpenCV's RANSAC is seeded through ``cv2.setRNGSeed``). A pair that PnP has no answer
for (a focal that is not positive, too few points, no pose found) gets the identity, with a warning in the log."""


def relative_pose_from_pair(forward: GeometryOutput, reverse: Optional[GeometryOutput] = None,
                            method: str = "procrustes") -> Tuple[torch.Tensor, torch.Tensor]:
    """The pose of view 1 relative to view 0 from the point maps of a pair.

    Args:
        forward: the pass on (view 0, view 1): points ``[B, 2, H, W, 3]`` in view 0's frame, conf ``[B, 2, H, W]``.
        reverse: the pass on (view 1, view 0), points in view 1's frame; required by ``procrustes``.
        method: one of :data:`POSE_METHODS`.

    Returns:
        ``(cam1_from_cam0 [B, 4, 4], reverse_scale [B])``: the rigid motion in the forward pass's scale, and the
        factor s with reverse-pass points ~= s * (forward-pass points moved into frame 1); 1 for ``pnp``.
    """
    check_choice(method, "method", POSE_METHODS)
    dims = check_shape(forward.points, "forward.points", "B 2 H W 3")
    if method == "procrustes":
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
    focal = estimate_focal(forward.points[:, 0])
    poses = []
    for b in range(dims["B"]):
        confident = forward.conf[b, 1] >= forward.conf[b, 1].median()
        poses.append(_pnp_or_no_motion(forward.points[b, 1].detach().cpu(), float(focal[b]), confident.cpu(), b)
                     .to(forward.points.dtype))
    return torch.stack(poses).to(forward.points.device), torch.ones(dims["B"], dtype=forward.points.dtype,
                                                                    device=forward.points.device)


def _pnp_or_no_motion(points: torch.Tensor, focal: float, mask: torch.Tensor, index: int) -> torch.Tensor:
    """PnP of one pair, or the identity where it has no answer (a degenerate point map, say an untrained model's).

    One pair without a pose must not end a whole evaluation; it is scored as a model that saw no motion, and said.
    """
    reason = None
    if not math.isfinite(focal) or focal <= 0:
        reason = f"the focal estimated from view 0's points is {focal}"
    else:
        try:
            return torch.as_tensor(pnp_ransac(points, focal, mask=mask))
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


MAX_LINK_RATIO = 1e3
"""Scale links between consecutive pairs are clipped to [1 / MAX_LINK_RATIO, MAX_LINK_RATIO]."""


def pair_scales(links: Sequence[Tuple[float, float]]) -> List[float]:
    """The scale of each pair k relative to pair 0, from ``links[k-1] = (median z of frame k as pair k-1 sees it,
    median z of frame k as pair k sees it)``: ``N-2`` links give ``N-1`` factors (the first is 1)."""
    factors = [1.0]
    for previous, current in links:
        # A degenerate pair (a median depth <= 0 from an untrained model) must not blow the trajectory up.
        ratio = float(previous) / float(current) if float(previous) > 0 and float(current) > 0 else 1.0
        factors.append(factors[-1] * min(max(ratio, MAX_LINK_RATIO ** -1), MAX_LINK_RATIO))
    return factors


def chain_pair_poses(pair_poses: Sequence[torch.Tensor], links: Sequence[Tuple[float, float]]) -> torch.Tensor:
    """Chain the relative poses of consecutive pairs (k, k+1) into one trajectory with a consistent scale.

    Each pair's translation is in its own forward pass's scale. Frame k+1 is seen by pair k (its view 1, in
    frame k+1: :func:`view1_depth`) and by pair k+1 (its view 0), so the ratio of the two median depths links the
    scales of consecutive pairs (:func:`pair_scales`).

    Args:
        pair_poses: N-1 tensors ``[4, 4]``, ``cam_{k+1}_from_cam_k`` of pair k in pair k's scale.
        links: N-2 tuples ``(median z of frame k+1 from pair k, median z of frame k+1 from pair k+1)``.

    Returns:
        ``world_from_cam [N, 4, 4]`` with world = frame 0, in the scale of pair 0.
    """
    if len(links) != max(len(pair_poses) - 1, 0):
        raise ValueError(f"need {max(len(pair_poses) - 1, 0)} depth links for {len(pair_poses)} pair poses, "
                         f"got {len(links)}")
    dtype = pair_poses[0].dtype if pair_poses else torch.float32
    trajectory: List[torch.Tensor] = [torch.eye(4, dtype=dtype)]
    for cam_next_from_cam, scale in zip(pair_poses, pair_scales(links)):
        step = cam_next_from_cam.detach().cpu().to(dtype).clone()
        step[:3, 3] = step[:3, 3] * scale
        trajectory.append(trajectory[-1] @ se3_inverse(step))
    return torch.stack(trajectory)
