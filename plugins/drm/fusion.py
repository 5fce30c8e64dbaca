"""How the Detail Restoration Module merges CNN features into a backbone's tokens at one injection site.

A fusion is built as ``cls(dim)`` and called as ``fusion(tokens [N, h*w, C], features [N, C, h, w]) -> tokens``,
``features`` being one ResNet level already projected to the token width ``C`` and grid ``(h, w)``. Every fusion
ends in a zero-initialised projection, so a freshly attached DRM returns the tokens unchanged (exactly).

Parameter counts below are per injection site at ``C = 768`` (DUSt3R ViT-B decoder width); the official wiring
has six sites.
"""

from __future__ import annotations

import torch
from torch import nn

from geoadapt.registry import Registry

__all__ = ["DRM_FUSIONS", "ZeroConvFusion", "CBAMFusion", "FeatureExchangeFusion"]

DRM_FUSIONS: Registry[type] = Registry("DRM fusion")
"""Fusion variants by name, for ``attach_drm(fusion=...)``."""


def zero_linear(dim: int) -> nn.Linear:
    """A ``dim -> dim`` linear map (a 1x1 convolution over tokens) whose weight and bias start at zero."""
    layer = nn.Linear(dim, dim)
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def _tokens(features: torch.Tensor) -> torch.Tensor:
    """``[N, C, h, w] -> [N, h*w, C]`` (row-major over the grid, as backbone tokens are)."""
    return features.flatten(2).transpose(1, 2)


@DRM_FUSIONS.register("zero_conv")
class ZeroConvFusion(nn.Module):
    """ColonAdapter's fusion: ``tokens + zero_conv(features)``, a zero-initialised 1x1 convolution.

    Parameters: ``C * C + C`` = 590,592 at C = 768.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.out = zero_linear(dim)

    def forward(self, tokens: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return tokens + self.out(_tokens(features))


@DRM_FUSIONS.register("cbam")
class CBAMFusion(nn.Module):
    """CBAM-style gating of the CNN features by channel and spatial attention computed from CNN *and* ViT features.

    Channel gate: a shared MLP (``2C -> C/16 -> C``) on the average- and max-pooled concatenation of both feature
    maps; spatial gate: a 7x7 convolution over the channel mean and max of the gated CNN features and of the ViT
    tokens. The gated features enter through a zero-initialised 1x1 convolution.

    Parameters: 2C * C/16 + C/16 + C/16 * C + C + 4 * 49 + 1 + C * C + C = 702,197 at C = 768.
    """

    def __init__(self, dim: int, reduction: int = 16, kernel_size: int = 7) -> None:
        super().__init__()
        hidden = max(dim // reduction, 1)
        self.channel_mlp = nn.Sequential(nn.Linear(2 * dim, hidden), nn.ReLU(), nn.Linear(hidden, dim))
        self.spatial = nn.Conv2d(4, 1, kernel_size, padding=kernel_size // 2)
        self.out = zero_linear(dim)

    def forward(self, tokens: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        vit = tokens.transpose(1, 2).reshape(features.shape)
        both = torch.cat([features, vit], dim=1)
        channel_gate = torch.sigmoid(self.channel_mlp(both.mean((2, 3))) + self.channel_mlp(both.amax((2, 3))))
        gated = features * channel_gate[:, :, None, None]
        stats = torch.cat([gated.mean(1, keepdim=True), gated.amax(1, keepdim=True),
                           vit.mean(1, keepdim=True), vit.amax(1, keepdim=True)], dim=1)
        gated = gated * torch.sigmoid(self.spatial(stats))
        return tokens + self.out(_tokens(gated))


@DRM_FUSIONS.register("feature_exchange")
class FeatureExchangeFusion(nn.Module):
    """A ViT-Adapter-style bidirectional exchange: the CNN features first read the ViT tokens (extractor), then the
    tokens read the updated CNN features (injector), each by pre-norm cross-attention.

    Dense multi-head attention over the token grid replaces ViT-Adapter's deformable attention (the grids are
    small); 8 heads (1 if C is not a multiple of 8). The injector's output projection starts at zero.

    Parameters: two attentions of 4 * (C * C + C) plus three LayerNorms of 2C = 4,729,344 at C = 768.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        heads = 8 if dim % 8 == 0 else 1
        self.norm_tokens = nn.LayerNorm(dim)
        self.norm_features = nn.LayerNorm(dim)
        self.norm_exchanged = nn.LayerNorm(dim)
        self.extract = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.inject = nn.MultiheadAttention(dim, heads, batch_first=True)
        nn.init.zeros_(self.inject.out_proj.weight)
        nn.init.zeros_(self.inject.out_proj.bias)

    def forward(self, tokens: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        vit = self.norm_tokens(tokens)
        cnn = _tokens(features)
        cnn = cnn + self.extract(self.norm_features(cnn), vit, vit, need_weights=False)[0]
        cnn = self.norm_exchanged(cnn)
        return tokens + self.inject(vit, cnn, cnn, need_weights=False)[0]
