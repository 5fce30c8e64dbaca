"""Photometric image similarity: SSIM maps."""

from __future__ import annotations

import kornia
import torch
import torch.nn.functional as F
from torch import nn

from geoadapt.checks import check_choice, check_in_range, check_same_shape, check_shape

__all__ = ["ssim", "ssim_dissimilarity", "SSIM", "SSIM_WINDOWS"]

SSIM_WINDOWS = ("gaussian", "box")

# The stabilising constants of Wang et al. (2004) for images in [0, 1].
_C1 = 0.01 ** 2
_C2 = 0.03 ** 2


def _box_ssim(x: torch.Tensor, y: torch.Tensor, window_size: int) -> torch.Tensor:
    # Monodepth2 / ColonAdapter variant: uniform window, reflection padding (kornia only offers a Gaussian window).
    pad = window_size // 2

    def local_mean(image: torch.Tensor) -> torch.Tensor:
        return F.avg_pool2d(F.pad(image, (pad, pad, pad, pad), mode="reflect"), window_size, stride=1)

    mu_x, mu_y = local_mean(x), local_mean(y)
    sigma_x = local_mean(x * x) - mu_x ** 2
    sigma_y = local_mean(y * y) - mu_y ** 2
    sigma_xy = local_mean(x * y) - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + _C1) * (2 * sigma_xy + _C2)
    denominator = (mu_x ** 2 + mu_y ** 2 + _C1) * (sigma_x + sigma_y + _C2)
    return numerator / denominator


def ssim(x: torch.Tensor, y: torch.Tensor, window_size: int = 3, *, window: str = "gaussian") -> torch.Tensor:
    """Per-pixel structural similarity of two images with values in [0, 1].

    Args:
        x: ``[B, C, H, W]`` first image.
        y: ``[B, C, H, W]`` second image.
        window_size: odd side of the local window.
        window: ``'gaussian'`` (kornia's SSIM, sigma 1.5, ``same`` size) or ``'box'`` (a uniform window with
            reflection padding, as Monodepth2 and ColonAdapter's photometric loss compute it).

    Returns:
        ``[B, C, H, W]`` SSIM in [-1, 1] (1 where the images agree).
    """
    dims = check_shape(x, "x", "B C H W")
    check_shape(y, "y", "B C H W", dims)
    check_same_shape(x, y, "x", "y")
    check_choice(window, "window", SSIM_WINDOWS)
    check_in_range(window_size, "window_size", 1)
    if window_size % 2 == 0:
        raise ValueError(f"window_size must be odd, got {window_size}")
    if window == "box":
        return _box_ssim(x, y, window_size)
    return kornia.metrics.ssim(x, y, window_size, max_val=1.0)


def ssim_dissimilarity(x: torch.Tensor, y: torch.Tensor, window_size: int = 3, *,
                       window: str = "gaussian") -> torch.Tensor:
    """``clamp((1 - ssim) / 2, 0, 1)``, the photometric-loss form: ``[B, C, H, W]`` (0 where the images agree)."""
    return ((1 - ssim(x, y, window_size, window=window)) / 2).clamp(0, 1)


class SSIM(nn.Module):
    """Module twin of :func:`ssim` (``dissimilarity=True`` gives :func:`ssim_dissimilarity`)."""

    def __init__(self, window_size: int = 3, *, window: str = "gaussian", dissimilarity: bool = False) -> None:
        super().__init__()
        check_choice(window, "window", SSIM_WINDOWS)
        self.window_size = window_size
        self.window = window
        self.dissimilarity = dissimilarity

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        function = ssim_dissimilarity if self.dissimilarity else ssim
        return function(x, y, self.window_size, window=self.window)
