"""A Monodepth2-style U-Net decoder with one prediction head per output scale."""

from __future__ import annotations

from typing import Dict, Optional, Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["UNetDecoder"]


def _conv3x3(in_channels: int, out_channels: int) -> nn.Conv2d:
    # Replicate padding (Monodepth2 reflects): it also works on the 1x1 coarsest features of small inputs.
    return nn.Conv2d(in_channels, out_channels, 3, padding=1, padding_mode="replicate")


def _conv_block(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(_conv3x3(in_channels, out_channels), nn.ELU(inplace=True))


class UNetDecoder(nn.Module):
    """Upsampling decoder over encoder features with skips; a 3x3 prediction conv at each of the finest scales.

    Args:
        encoder_channels: channels of the encoder features, finest first (``[64, 64, 128, 256, 512]``).
        out_channels: channels of each prediction.
        scales: number of output scales; scale s has 1/2^s of the input resolution.
        channels: decoder widths per level, finest first (Monodepth2: 16, 32, 64, 128, 256).
        activation: applied to every prediction (e.g. ``nn.Tanh()``), or None.
        head_init_std: if given, the prediction convs start as N(0, std) with zero bias, so the initial output is
            close to zero (the AF-SfMLearner flow decoder uses 1e-5).

    ``forward(features, size=(H, W)) -> {s: [B, out_channels, ~H/2^s, ~W/2^s]}``.
    """

    def __init__(self, encoder_channels: Sequence[int], out_channels: int, scales: int = 4,
                 channels: Sequence[int] = (16, 32, 64, 128, 256), activation: Optional[nn.Module] = None,
                 head_init_std: Optional[float] = None) -> None:
        super().__init__()
        levels = len(encoder_channels)
        if len(channels) != levels:
            raise ValueError(f"channels must give one width per encoder level ({levels}), got {list(channels)}")
        if not 1 <= scales <= levels:
            raise ValueError(f"scales must be in [1, {levels}] for {levels} encoder levels, got {scales}")
        self.scales = scales
        self.upconvs_in = nn.ModuleList()
        self.upconvs_out = nn.ModuleList()
        in_channels = encoder_channels[-1]
        for level in reversed(range(levels)):
            self.upconvs_in.append(_conv_block(in_channels, channels[level]))
            skip = encoder_channels[level - 1] if level > 0 else 0
            self.upconvs_out.append(_conv_block(channels[level] + skip, channels[level]))
            in_channels = channels[level]
        self.heads = nn.ModuleList(_conv3x3(channels[s], out_channels) for s in range(scales))
        if head_init_std is not None:
            for head in self.heads:
                nn.init.normal_(head.weight, std=head_init_std)
                nn.init.zeros_(head.bias)
        self.activation = activation if activation is not None else nn.Identity()

    def forward(self, features: Sequence[torch.Tensor], size: Sequence[int]) -> Dict[int, torch.Tensor]:
        levels = len(features)
        outputs: Dict[int, torch.Tensor] = {}
        x = features[-1]
        for step, level in enumerate(reversed(range(levels))):
            x = self.upconvs_in[step](x)
            # Upsample to the skip's size rather than by exactly 2, so any input size works.
            target_size = features[level - 1].shape[-2:] if level > 0 else tuple(size)
            x = F.interpolate(x, size=target_size, mode="nearest")
            if level > 0:
                x = torch.cat([x, features[level - 1]], dim=1)
            x = self.upconvs_out[step](x)
            if level < self.scales:
                outputs[level] = self.activation(self.heads[level](x))
        return outputs
