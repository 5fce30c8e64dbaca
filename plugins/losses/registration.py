"""Losses of the affiliation nets: flow registration (Laplacian pyramid L1 + flow smoothness) and appearance."""

from __future__ import annotations

from typing import Tuple

import torch
from kornia.geometry.transform import build_laplacian_pyramid

from geoadapt.checks import check_in_range, check_same_shape, check_shape
from geoadapt.registry import LOSSES

from .common import LossModule, Terms, masked_mean
from .smoothness import appearance_smoothness, edge_aware_smoothness

__all__ = [
    "laplacian_pyramid_l1",
    "flow_registration_loss",
    "appearance_constraint_term",
    "appearance_loss",
    "FlowRegistrationLoss",
    "AppearanceLoss",
]


def laplacian_pyramid_l1(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, *,
                         levels: int = 5) -> torch.Tensor:
    """Mean over pyramid levels of the mean L1 between Laplacian pyramids of the masked images.

    Args:
        prediction, target: ``[B, C, H, W]``; mask: ``[B, H, W]`` (multiplied into both images first).
        levels: pyramid levels (5, with kornia's 5x5 Gaussian).
    """
    check_shape(prediction, "prediction", "B C H W")
    check_same_shape(prediction, target, "prediction", "target")
    check_in_range(levels, "levels", 1)
    weight = mask.unsqueeze(1).to(prediction.dtype)
    pyramid_prediction = build_laplacian_pyramid(prediction * weight, levels, minimal_padding=True)
    pyramid_target = build_laplacian_pyramid(target * weight, levels, minimal_padding=True)
    return torch.stack([(p - t).abs().mean() for p, t in zip(pyramid_prediction, pyramid_target)]).mean()


def flow_registration_loss(registered: torch.Tensor, target: torch.Tensor, visible: torch.Tensor,
                           flow: torch.Tensor, *, scale: int = 0, flow_smoothness: float = 1e-3,
                           levels: int = 5) -> Tuple[torch.Tensor, Terms]:
    """The flow net's own loss at one scale: Laplacian L1 of registered vs target + edge-aware flow smoothness.

    Args:
        registered: ``[B, 3, H, W]`` the source warped by ``flow``; target: ``[B, 3, H, W]`` (ColonAdapter uses the
            brightness-calibrated target, detached); visible: ``[B, H, W]``; flow: ``[B, 2, H, W]``.
        scale: the flow's scale; smoothness is divided by 2^scale.
        flow_smoothness: smoothness weight (official: 1e-3).
        levels: Laplacian pyramid levels.
    """
    check_shape(flow, "flow", "B 2 H W")
    check_in_range(flow_smoothness, "flow_smoothness", 0.0)
    data = laplacian_pyramid_l1(registered, target, visible, levels=levels)
    smooth = edge_aware_smoothness(flow, target) / (2 ** scale)
    loss = data + flow_smoothness * smooth
    return loss, {"flow_registration": data.detach(), "flow_smoothness": smooth.detach()}


def appearance_constraint_term(calibrated: torch.Tensor, registered: torch.Tensor, visible: torch.Tensor
                               ) -> torch.Tensor:
    """AF-SfMLearner's transform constraint: mean over visible pixels of the channel-mean
    ``|calibrated - registered|``, the registered source detached (the calibrated target moves towards it).

    Args:
        calibrated, registered: ``[B, 3, H, W]``; visible: ``[B, H, W]``.
    """
    return masked_mean((calibrated - registered.detach()).abs().mean(dim=1), visible)


def appearance_loss(calibrated: torch.Tensor, registered: torch.Tensor, appearance: torch.Tensor,
                    target: torch.Tensor, visible: torch.Tensor, *, appearance_constraint: float = 0.01,
                    appearance_smoothness_weight: float = 0.01) -> Tuple[torch.Tensor, Terms]:
    """The appearance net's terms at one scale (AF-SfMLearner's transform constraint and smoothness).

    Args:
        calibrated: ``[B, 3, H, W]`` clamp(target + appearance * visible, 0, 1).
        registered: ``[B, 3, H, W]`` the flow-registered source (detached inside: the constraint pulls the
            calibrated target towards it, not the other way round).
        appearance: ``[B, 3, H, W]`` the appearance net's output; target: ``[B, 3, H, W]``;
        visible: ``[B, H, W]``.
        appearance_constraint, appearance_smoothness_weight: weights (official: 0.01 each).
    """
    check_in_range(appearance_constraint, "appearance_constraint", 0.0)
    check_in_range(appearance_smoothness_weight, "appearance_smoothness_weight", 0.0)
    constraint = appearance_constraint_term(calibrated, registered, visible)
    smooth = appearance_smoothness(appearance, target, registered, visible)
    loss = appearance_constraint * constraint + appearance_smoothness_weight * smooth
    return loss, {"appearance_constraint": constraint.detach(), "appearance_smoothness": smooth.detach()}


@LOSSES.register("flow_registration")
class FlowRegistrationLoss(LossModule):
    """Module twin of :func:`flow_registration_loss`."""

    function = staticmethod(flow_registration_loss)


@LOSSES.register("appearance")
class AppearanceLoss(LossModule):
    """Module twin of :func:`appearance_loss`."""

    function = staticmethod(appearance_loss)
