"""Relative camera pose from a pair model's point maps, and trajectories chained from consecutive pairs.

Convention: :mod:`geoadapt.conventions`. For a pair (s, t) the forward pass gives X^(s;s) and X^(t;s) in frame s, the
reverse pass X^(t;t) and X^(s;t) in frame t. Each pass has its own unknown scale; the poses returned here are in
the scale of the forward pass, so consecutive pairs can be chained once their scales are linked
(:func:`chain_pair_poses`).
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import torch

from ..checks import check_choice, check_shape
from ..geometry import estimate_focal, pnp_ransac, relative_pose_from_points, se3_inverse
from ..output import GeometryOutput

__all__ = ["POSE_METHODS", "relative_pose_from_pair", "chain_pair_poses"]

POSE_METHODS = ("procrustes", "pnp")
"""``procrustes`` (the default): confidence-weighted similarity Procrustes between the two passes' point maps of
the same pixels; deterministic, uses every pixel, needs the reverse pass. ``pnp``: PnP-RANSAC of the forward pass's
X^(t;s) against the pixels of view t, with the focal estimated from X^(s;s) (a shared camera); needs no reverse
pass but samples at random (OpenCV's RANSAC is seeded through ``cv2.setRNGSeed``)."""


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
        poses.append(torch.as_tensor(pnp_ransac(forward.points[b, 1].detach().cpu(), float(focal[b]),
                                                mask=confident.cpu()), dtype=forward.points.dtype))
    return torch.stack(poses).to(forward.points.device), torch.ones(dims["B"], dtype=forward.points.dtype,
                                                                    device=forward.points.device)


def chain_pair_poses(pair_poses: Sequence[torch.Tensor], depth_in_next: Sequence[Tuple[torch.Tensor, torch.Tensor]]
                     ) -> torch.Tensor:
    """Chain the relative poses of consecutive pairs (k, k+1) into one trajectory with a consistent scale.

    Each pair's translation is in its own forward pass's scale. Frame k+1 is seen by pair k (its reverse-side
    prediction, moved to frame k+1) and by pair k+1 (its own forward view), so the ratio of their median depths
    links the scales of consecutive pairs.

    Args:
        pair_poses: N-1 tensors ``[4, 4]``, ``cam_{k+1}_from_cam_k`` of pair k in pair k's scale.
        depth_in_next: N-2 tuples ``(z_from_pair_k [H, W], z_from_pair_k1 [H, W])``: frame k+1's depth as pair k
            predicts it (in pair k's scale) and as pair k+1 predicts it (in pair k+1's scale).

    Returns:
        ``world_from_cam [N, 4, 4]`` with world = frame 0, in the scale of pair 0.
    """
    if len(depth_in_next) != max(len(pair_poses) - 1, 0):
        raise ValueError(f"need {max(len(pair_poses) - 1, 0)} depth pairs for {len(pair_poses)} pair poses, "
                         f"got {len(depth_in_next)}")
    dtype = pair_poses[0].dtype if pair_poses else torch.float32
    trajectory: List[torch.Tensor] = [torch.eye(4, dtype=dtype)]
    scale = 1.0  # pair k's units expressed in pair 0's units
    for k, cam_next_from_cam in enumerate(pair_poses):
        if k > 0:
            previous_z, current_z = depth_in_next[k - 1]
            scale = scale * float(previous_z.median() / current_z.median().clamp_min(1e-12))
        step = cam_next_from_cam.clone()
        step[:3, 3] = step[:3, 3] * scale
        trajectory.append(trajectory[-1] @ se3_inverse(step))
    return torch.stack(trajectory)
