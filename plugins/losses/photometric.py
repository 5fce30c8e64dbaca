"""Photometric losses: the SSIM + L1 reconstruction error, and ColonAdapter's confidence-weighted form (eq. 5).

Convention: a *target* frame is reconstructed from a *source* frame by ``inverse_warp`` with the target's depth,
K and ``source_from_target``; errors live on the target's pixel grid.
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch

from geoadapt.checks import check_in_range, check_same_shape, check_shape
from geoadapt.geometry import inverse_warp, ssim_dissimilarity
from geoadapt.registry import LOSSES

from .common import LossModule, Terms, masked_mean

__all__ = [
    "photometric_error",
    "photometric_loss",
    "confidence_weighted_loss",
    "confidence_photometric_loss",
    "PhotometricLoss",
    "ConfidencePhotometricLoss",
]

CONFIDENCE_FLOOR = 1e-6
"""log C is taken of max(C, this), so a zero or negative confidence never gives -inf or NaN."""


def photometric_error(prediction: torch.Tensor, target: torch.Tensor, *, alpha: float = 0.85,
                      window_size: int = 3, window: str = "box") -> torch.Tensor:
    """Per-pixel ``alpha * (1 - SSIM) / 2 + (1 - alpha) * |prediction - target|``, channel-averaged (paper eq. 4).

    Args:
        prediction, target: ``[B, C, H, W]``.
        alpha: SSIM weight (0.85).
        window_size: SSIM window (3x3 as in Monodepth2 / ColonAdapter).
        window: ``"box"`` (uniform window, reflection padding: the official loss) or ``"gaussian"`` (kornia's).

    Returns:
        ``[B, H, W]``, in [0, 1] for images in [0, 1].
    """
    check_shape(prediction, "prediction", "B C H W")
    check_same_shape(prediction, target, "prediction", "target")
    check_in_range(alpha, "alpha", 0.0, 1.0)
    dissimilarity = ssim_dissimilarity(prediction, target, window_size, window=window)
    l1 = (prediction - target).abs()
    return (alpha * dissimilarity + (1.0 - alpha) * l1).mean(dim=1)


def photometric_loss(target: torch.Tensor, source: torch.Tensor, depth: torch.Tensor, K: torch.Tensor,
                     source_from_target: torch.Tensor, mask: Optional[torch.Tensor] = None, *,
                     alpha: float = 0.85) -> Tuple[torch.Tensor, Terms]:
    """Reconstruct ``target`` from ``source`` through ``depth`` and the pose; mean error over valid pixels.

    Args:
        target, source: ``[B, 3, H, W]`` images.
        depth: ``[B, H, W]`` the target's z-depth.
        K: ``[B, 3, 3]`` intrinsics of both frames.
        source_from_target: ``[B, 4, 4]``.
        mask: ``[B, H, W]`` optional extra validity (e.g. visibility); combined with "projects inside the source".
        alpha: SSIM weight.

    Returns:
        ``(loss, {"photometric": loss})``; 0 when no pixel is valid.
    """
    reconstruction, inside = inverse_warp(source, depth, K, source_from_target)
    valid = inside if mask is None else inside & mask.bool()
    loss = masked_mean(photometric_error(reconstruction, target, alpha=alpha), valid)
    return loss, {"photometric": loss.detach()}


def confidence_weighted_loss(error: torch.Tensor, confidence: torch.Tensor, mask: Optional[torch.Tensor] = None, *,
                             beta: float = 0.2) -> Tuple[torch.Tensor, Terms]:
    """DUSt3R-style confidence-aware loss on a per-pixel error: mean of ``C * error - beta * log C``.

    Args:
        error: ``[B, H, W]`` per-pixel loss (e.g. :func:`photometric_error`).
        confidence: ``[B, H, W]`` positive confidence (DUSt3R / VGGT heads give C >= 1).
        mask: ``[B, H, W]`` valid pixels, optional.
        beta: weight of the ``-log C`` regulariser (ColonAdapter: 0.2).

    Returns:
        ``(loss, {"confidence_weighted": loss, "log_confidence": mean log C})``. **The loss can be negative**:
        with C >= 1 the ``-beta log C`` term is <= 0, and it wins wherever the error is below ``beta / C``.
        0 when no pixel is valid.
    """
    check_shape(error, "error", "B H W")
    check_same_shape(error, confidence, "error", "confidence")
    check_in_range(beta, "beta", 0.0)
    log_confidence = confidence.clamp(min=CONFIDENCE_FLOOR).log()
    loss = masked_mean(confidence * error - beta * log_confidence, mask)
    return loss, {"confidence_weighted": loss.detach(), "log_confidence": masked_mean(log_confidence, mask).detach()}


def confidence_photometric_loss(error_t: torch.Tensor, confidence_t: torch.Tensor, mask_t: Optional[torch.Tensor],
                                error_other: torch.Tensor, mask_other: Optional[torch.Tensor], *,
                                beta: float = 0.2, lambda_conf: float = 0.9,
                                lambda_photo: float = 0.1) -> Tuple[torch.Tensor, Terms]:
    """Paper eq. 5: ``lambda_conf * mean_t(C l - beta log C) + lambda_photo * mean_other(l)``.

    Frame t (whose confidence C^{t;t} is used) is reconstructed with the confidence weighting; the other frame of
    the pair (t-1 in the paper) with the plain photometric error, so that pixels of low confidence in t are still
    supervised through the other frame.

    Args:
        error_t: ``[B, H, W]`` photometric error of frame t; confidence_t: ``[B, H, W]``; mask_t: its valid pixels.
        error_other: ``[B, H, W]`` photometric error of the other frame; mask_other: its valid pixels.
        beta, lambda_conf, lambda_photo: the weights (defaults: the official values).

    Returns:
        ``(loss, terms)`` with ``confidence_weighted`` and ``photometric_other``. May be negative (see
        :func:`confidence_weighted_loss`).
    """
    conf_loss, terms = confidence_weighted_loss(error_t, confidence_t, mask_t, beta=beta)
    plain = masked_mean(error_other, mask_other)
    loss = lambda_conf * conf_loss + lambda_photo * plain
    return loss, {**terms, "photometric_other": plain.detach(), "conf_photometric": loss.detach()}


@LOSSES.register("photometric")
class PhotometricLoss(LossModule):
    """Module twin of :func:`photometric_loss`."""

    function = staticmethod(photometric_loss)


@LOSSES.register("confidence_photometric")
class ConfidencePhotometricLoss(LossModule):
    """Module twin of :func:`confidence_photometric_loss`."""

    function = staticmethod(confidence_photometric_loss)
