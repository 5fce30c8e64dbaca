"""Geometry consistency between the four point maps of a bidirectional pass (paper eqs. 6-8).

Convention: a pair (a, b) run in both orders gives ``X^(a;a)``, ``X^(b;a)`` (forward pass, in a's camera frame)
and ``X^(b;b)``, ``X^(a;b)`` (reverse pass, in b's frame); ``X^(i;j)`` lives on frame i's pixel grid.
A flow "on b's grid into a" is what ``flow_warp(image_a, flow)`` uses to resample frame a on b's grid.
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch

from geoadapt.checks import check_in_range, check_shape
from geoadapt.geometry import flow_warp, transform_points

from geoadapt.registry import LOSSES

from .common import LossModule, Terms, masked_mean, mean_distance

__all__ = [
    "valid_points",
    "shared_scale_normalisation",
    "flow_consistency_term",
    "pose_consistency_term",
    "bidirectional_flow_consistency",
    "bidirectional_pose_consistency",
    "geometry_consistency_loss",
    "GeometryConsistencyLoss",
]


def valid_points(points: torch.Tensor, max_depth: float = float("inf")) -> torch.Tensor:
    """``[..., H, W]`` bool: finite points with z in (0, max_depth]."""
    z = points[..., 2]
    return torch.isfinite(points).all(dim=-1) & (z > 0) & (z <= max_depth)


def shared_scale_normalisation(forward_points: torch.Tensor, reverse_points: torch.Tensor,
                               forward_valid: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Divide both passes' point maps by one factor: the forward pass's mean distance to the origin.

    Because the reverse pass is divided by the forward pass's factor (not its own), a scale mismatch between the
    passes survives normalisation, and the geometry terms see and penalise it (ColonAdapter's design).

    Args:
        forward_points: ``[B, 2, H, W, 3]`` X^(a;a), X^(b;a).
        reverse_points: ``[B, 2, H, W, 3]`` X^(b;b), X^(a;b).
        forward_valid: ``[B, 2, H, W]`` which forward points count for the factor.

    Returns:
        ``(forward_normalised, reverse_normalised, factor [B])``.
    """
    dims = check_shape(forward_points, "forward_points", "B 2 H W 3")
    check_shape(reverse_points, "reverse_points", "B 2 H W 3", dims)
    check_shape(forward_valid, "forward_valid", "B 2 H W", dims)
    factor = mean_distance(forward_points, forward_valid.bool())
    scale = factor.view(-1, 1, 1, 1, 1)
    return forward_points / scale, reverse_points / scale, factor


def flow_consistency_term(cross_points: torch.Tensor, own_points: torch.Tensor, flow: torch.Tensor,
                          mask: Optional[torch.Tensor] = None, own_valid: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Eq. 6, one direction: ``X^(b;a)`` against ``X^(a;a)`` resampled on b's grid through the flow.

    Args:
        cross_points: ``[B, H, W, 3]`` X^(b;a), frame b's points in a's frame, on b's grid (trained by this term).
        own_points: ``[B, H, W, 3]`` X^(a;a), on a's grid. **Detached** here, as in the official code: the term
            trains only the cross-view output.
        flow: ``[B, 2, H, W]`` on b's grid into a (no gradient is taken through it).
        mask: ``[B, H, W]`` where b's pixel is visible in a (and X^(b;a) is valid).
        own_valid: ``[B, H, W]`` where X^(a;a) is valid; a pixel counts only if it samples valid points alone.

    Returns:
        the masked mean over pixels of the L1 distance summed over x, y, z.
    """
    dims = check_shape(cross_points, "cross_points", "B H W 3")
    check_shape(own_points, "own_points", "B H W 3", dims)
    check_shape(flow, "flow", "B 2 H W", dims)
    own = torch.nan_to_num(own_points.detach(), nan=0.0, posinf=0.0, neginf=0.0)  # no NaN bleeds into neighbours
    if own_valid is not None:
        own = torch.cat([own, own_valid.unsqueeze(-1).to(own.dtype)], dim=-1)
    resampled, inside = flow_warp(own.permute(0, 3, 1, 2), flow.detach())
    valid = inside if mask is None else inside & mask.bool()
    if own_valid is not None:
        valid = valid & (resampled[:, 3] > 1 - 1e-4)
    distance = (cross_points.permute(0, 3, 1, 2) - resampled[:, :3]).abs().sum(dim=1)
    return masked_mean(distance, valid.detach())


def pose_consistency_term(cross_points: torch.Tensor, own_points: torch.Tensor, own_from_other: torch.Tensor,
                          mask: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Eq. 7, one direction: ``X^(b;a)`` moved into b's frame by the pose net's ``b_from_a`` against ``X^(b;b)``.

    Args:
        cross_points: ``[B, H, W, 3]`` X^(b;a); own_points: ``[B, H, W, 3]`` X^(b;b) (same grid).
        own_from_other: ``[B, 4, 4]`` b_from_a.
        mask: ``[B, H, W]`` optional (the official code uses every pixel).

    Returns:
        the mean over pixels of the Euclidean distance (as the official code; the paper writes L1).
    """
    dims = check_shape(cross_points, "cross_points", "B H W 3")
    check_shape(own_points, "own_points", "B H W 3", dims)
    check_shape(own_from_other, "own_from_other", "B 4 4", dims)
    moved = transform_points(own_from_other, cross_points)
    return masked_mean((moved - own_points).norm(dim=-1), mask)


def bidirectional_flow_consistency(forward_points: torch.Tensor, reverse_points: torch.Tensor,
                                   flow_b_into_a: torch.Tensor, visible_b: torch.Tensor,
                                   flow_a_into_b: torch.Tensor, visible_a: torch.Tensor,
                                   forward_valid: torch.Tensor, reverse_valid: torch.Tensor) -> torch.Tensor:
    """T_flow of eq. 8: :func:`flow_consistency_term` in both directions of the pair (a, b), summed (as the
    official code). Shapes as :func:`geometry_consistency_loss`; the valid masks are required here."""
    x_aa, x_ba = forward_points.unbind(1)
    x_bb, x_ab = reverse_points.unbind(1)
    valid_aa, valid_ba = forward_valid.bool().unbind(1)
    valid_bb, valid_ab = reverse_valid.bool().unbind(1)
    return (flow_consistency_term(x_ba, x_aa, flow_b_into_a, visible_b.bool() & valid_ba, valid_aa)
            + flow_consistency_term(x_ab, x_bb, flow_a_into_b, visible_a.bool() & valid_ab, valid_bb))


def bidirectional_pose_consistency(forward_points: torch.Tensor, reverse_points: torch.Tensor,
                                   b_from_a: torch.Tensor, a_from_b: torch.Tensor,
                                   forward_valid: torch.Tensor, reverse_valid: torch.Tensor) -> torch.Tensor:
    """T_pose of eq. 8: :func:`pose_consistency_term` in both directions of the pair (a, b), averaged (the
    official code divides by 2), over the pixels where both compared points are valid."""
    x_aa, x_ba = forward_points.unbind(1)
    x_bb, x_ab = reverse_points.unbind(1)
    valid_aa, valid_ba = forward_valid.bool().unbind(1)
    valid_bb, valid_ab = reverse_valid.bool().unbind(1)
    return 0.5 * (pose_consistency_term(x_ba, x_bb, b_from_a, valid_ba & valid_bb)
                  + pose_consistency_term(x_ab, x_aa, a_from_b, valid_ab & valid_aa))


def geometry_consistency_loss(forward_points: torch.Tensor, reverse_points: torch.Tensor,
                              flow_b_into_a: torch.Tensor, visible_b: torch.Tensor,
                              flow_a_into_b: torch.Tensor, visible_a: torch.Tensor,
                              b_from_a: torch.Tensor, a_from_b: torch.Tensor, *,
                              forward_valid: Optional[torch.Tensor] = None,
                              reverse_valid: Optional[torch.Tensor] = None,
                              lambda_flow: float = 0.1, lambda_pose: float = 1.0) -> Tuple[torch.Tensor, Terms]:
    """Eq. 8: ``lambda_flow * T_flow + lambda_pose * T_pose`` over both directions of the pair (a, b).

    Args:
        forward_points: ``[B, 2, H, W, 3]`` X^(a;a), X^(b;a); reverse_points: ``[B, 2, H, W, 3]`` X^(b;b), X^(a;b),
            normalised with one shared scale (:func:`shared_scale_normalisation`).
        flow_b_into_a: ``[B, 2, H, W]`` on b's grid into a; visible_b: ``[B, H, W]`` its visibility mask.
        flow_a_into_b: ``[B, 2, H, W]`` on a's grid into b; visible_a: ``[B, H, W]``.
        b_from_a, a_from_b: ``[B, 4, 4]`` the pose net's transforms.
        forward_valid, reverse_valid: ``[B, 2, H, W]`` which points are valid (default: all finite ones); a pixel
            counts only where both maps compared are valid.
        lambda_flow, lambda_pose: weights (official: 0.1 and 1.0).

    Returns:
        ``(loss, {"geometry_flow": T_flow, "geometry_pose": T_pose})``. T_flow sums the two directions (as the
        official code); T_pose averages them (the official code divides by 2).
    """
    dims = check_shape(forward_points, "forward_points", "B 2 H W 3")
    check_shape(reverse_points, "reverse_points", "B 2 H W 3", dims)
    check_in_range(lambda_flow, "lambda_flow", 0.0)
    check_in_range(lambda_pose, "lambda_pose", 0.0)
    forward_valid = valid_points(forward_points, float("inf")) if forward_valid is None else forward_valid
    reverse_valid = valid_points(reverse_points, float("inf")) if reverse_valid is None else reverse_valid
    flow_term = bidirectional_flow_consistency(forward_points, reverse_points, flow_b_into_a, visible_b,
                                               flow_a_into_b, visible_a, forward_valid, reverse_valid)
    pose_term = bidirectional_pose_consistency(forward_points, reverse_points, b_from_a, a_from_b,
                                               forward_valid, reverse_valid)
    loss = lambda_flow * flow_term + lambda_pose * pose_term
    return loss, {"geometry_flow": flow_term.detach(), "geometry_pose": pose_term.detach()}


@LOSSES.register("geometry_consistency")
class GeometryConsistencyLoss(LossModule):
    """Module twin of :func:`geometry_consistency_loss`."""

    function = staticmethod(geometry_consistency_loss)
