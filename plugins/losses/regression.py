"""DUSt3R's supervised 3D regression losses, for pretraining on pairs with ground truth.

Semantics as the official criteria (checked against golden values in ``tests/plugins/test_regression.py``):
``ConfLoss(Regr3D(L21, norm_mode='avg_dis'), alpha)``, ``Regr3D(L21, norm_mode='avg_dis')`` and
``Regr3D_ScaleShiftInv(L21, gt_scale=True)``. Predicted and ground-truth points are both in view 0's camera frame.
Means are over all valid pixels of a view across the whole batch (not per sample).
"""

from __future__ import annotations

from typing import Tuple

import torch

from geoadapt.checks import check_in_range, check_shape
from geoadapt.registry import LOSSES

from .common import LossModule, Terms, masked_mean, mean_distance
from .photometric import confidence_weighted_loss

__all__ = [
    "normalise_pointmaps",
    "regr3d_loss",
    "conf_regr3d_loss",
    "regr3d_scale_shift_inv_loss",
    "Regr3DLoss",
    "ConfRegr3DLoss",
    "Regr3DScaleShiftInvLoss",
]


def _check(pred_points: torch.Tensor, gt_points: torch.Tensor, valid: torch.Tensor) -> None:
    dims = check_shape(pred_points, "pred_points", "B S H W 3")
    check_shape(gt_points, "gt_points", "B S H W 3", dims)
    check_shape(valid, "valid", "B S H W", dims)


def normalise_pointmaps(points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``points [B, S, H, W, 3]`` divided per sample by the mean distance of its valid points (all views)."""
    return points / mean_distance(points, valid).view(-1, 1, 1, 1, 1)


def _per_view_distances(pred_points: torch.Tensor, gt_points: torch.Tensor) -> torch.Tensor:
    return (pred_points - torch.nan_to_num(gt_points)).norm(dim=-1)


def _sum_over_views(distances: torch.Tensor, valid: torch.Tensor, name: str) -> Tuple[torch.Tensor, Terms]:
    per_view = [masked_mean(distances[:, view], valid[:, view]) for view in range(distances.shape[1])]
    loss = torch.stack(per_view).sum()
    return loss, {f"{name}_{view + 1}": value.detach() for view, value in enumerate(per_view)}


def regr3d_loss(pred_points: torch.Tensor, gt_points: torch.Tensor, valid: torch.Tensor) -> Tuple[torch.Tensor, Terms]:
    """Sum over views of the mean Euclidean distance between 'avg_dis'-normalised prediction and ground truth.

    Args:
        pred_points: ``[B, S, H, W, 3]``; gt_points: ``[B, S, H, W, 3]`` (view 0's frame); valid: ``[B, S, H, W]``.

    Returns:
        ``(loss, {"regr3d_1": ..., "regr3d_2": ...})``.
    """
    _check(pred_points, gt_points, valid)
    valid = valid.bool()
    distances = _per_view_distances(normalise_pointmaps(pred_points, valid), normalise_pointmaps(gt_points, valid))
    return _sum_over_views(distances, valid, "regr3d")


def conf_regr3d_loss(pred_points: torch.Tensor, confidence: torch.Tensor, gt_points: torch.Tensor,
                     valid: torch.Tensor, *, alpha: float = 0.2) -> Tuple[torch.Tensor, Terms]:
    """DUSt3R's confidence-aware regression: per view, mean over valid pixels of ``C * dist - alpha * log C``.

    Args:
        pred_points: ``[B, S, H, W, 3]``; confidence: ``[B, S, H, W]`` (>= 1); gt_points: ``[B, S, H, W, 3]``;
        valid: ``[B, S, H, W]``.
        alpha: weight of ``-log C`` (0.2).

    Returns:
        ``(loss, terms)``: the sum over views; terms ``conf_loss_i`` and ``regr3d_i`` per view i = 1..S. The loss can
        be negative.
    """
    _check(pred_points, gt_points, valid)
    check_shape(confidence, "confidence", "B S H W")
    check_in_range(alpha, "alpha", 0.0)
    valid = valid.bool()
    distances = _per_view_distances(normalise_pointmaps(pred_points, valid), normalise_pointmaps(gt_points, valid))
    _, terms = _sum_over_views(distances, valid, "regr3d")
    per_view = [confidence_weighted_loss(distances[:, view], confidence[:, view], valid[:, view], beta=alpha)[0]
                for view in range(distances.shape[1])]
    loss = torch.stack(per_view).sum()
    terms.update({f"conf_loss_{view + 1}": value.detach() for view, value in enumerate(per_view)})
    return loss, terms


def _nanmedian(values: torch.Tensor, valid: torch.Tensor, dims: int) -> torch.Tensor:
    """Per sample median over the valid entries; ``values [B, ..., *tail]`` with ``dims`` trailing dims kept."""
    masked = torch.where(valid.view(*valid.shape, *([1] * dims)), values, torch.full_like(values, float("nan")))
    flat = masked.reshape(values.shape[0], -1, *values.shape[values.dim() - dims:])
    return torch.nanmedian(flat, dim=1).values


def regr3d_scale_shift_inv_loss(pred_points: torch.Tensor, gt_points: torch.Tensor, valid: torch.Tensor, *,
                                gt_scale: bool = True) -> Tuple[torch.Tensor, Terms]:
    """DUSt3R's test criterion: regression after removing the median depth shift and the median scale.

    The prediction is 'avg_dis'-normalised (the ground truth too unless ``gt_scale``); then each has its joint
    (all views) median z subtracted; then the scale, the median distance to the median point, is matched: the
    prediction is rescaled to the ground truth's scale (``gt_scale``) or both are divided by their own.

    Args:
        pred_points, gt_points: ``[B, S, H, W, 3]``; valid: ``[B, S, H, W]``.
        gt_scale: keep the ground truth's metric scale.

    Returns:
        ``(loss, {"regr3d_scale_shift_inv_i": ...})``.
    """
    _check(pred_points, gt_points, valid)
    valid = valid.bool()
    pred = normalise_pointmaps(pred_points, valid)
    gt = torch.nan_to_num(gt_points) if gt_scale else normalise_pointmaps(gt_points, valid)
    aligned = []
    for points in (pred, gt):
        shift = _nanmedian(points[..., 2], valid, 0)
        points = torch.cat([points[..., :2], points[..., 2:] - shift.view(-1, 1, 1, 1, 1)], dim=-1)
        centre = _nanmedian(points, valid, 1)
        scale = _nanmedian((points - centre.view(-1, 1, 1, 1, 3)).norm(dim=-1), valid, 0)
        aligned.append((points, scale))
    (pred, pred_scale), (gt, gt_scale_value) = aligned
    pred_scale = pred_scale.clamp(1e-3, 1e3).view(-1, 1, 1, 1, 1)
    if gt_scale:
        pred = pred * gt_scale_value.view(-1, 1, 1, 1, 1) / pred_scale
    else:
        pred = pred / pred_scale
        gt = gt / gt_scale_value.view(-1, 1, 1, 1, 1)
    return _sum_over_views(_per_view_distances(pred, gt), valid, "regr3d_scale_shift_inv")


@LOSSES.register("regr3d")
class Regr3DLoss(LossModule):
    """Module twin of :func:`regr3d_loss`."""

    function = staticmethod(regr3d_loss)


@LOSSES.register("conf_regr3d_loss")
class ConfRegr3DLoss(LossModule):
    """Module twin of :func:`conf_regr3d_loss`."""

    function = staticmethod(conf_regr3d_loss)


@LOSSES.register("regr3d_scale_shift_inv")
class Regr3DScaleShiftInvLoss(LossModule):
    """Module twin of :func:`regr3d_scale_shift_inv_loss`."""

    function = staticmethod(regr3d_scale_shift_inv_loss)
