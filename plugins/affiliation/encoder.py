"""The ResNet encoder shared by the affiliation networks: an image pair stacked into 6 channels, timm features."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

import timm
import torch
from torch import nn

from geoadapt.weights import resolve_pretrained

from ..encoders import warn_random_encoder

__all__ = ["PairEncoderConfig", "PairEncoder"]


@dataclass
class PairEncoderConfig:
    """How an affiliation net encodes its image pair.

    Attributes:
        encoder: a timm model name with ``features_only`` support (``resnet18`` as in ColonAdapter).
        pretrained: a local ImageNet weights file for ``encoder`` (``.safetensors`` / ``.pth``), or None for a
            random init (with a warning, once per net and process). timm adapts the 3-channel first convolution
            to the 6 stacked channels. Never downloaded.
    """

    encoder: str = "resnet18"
    pretrained: Optional[str] = None

    def __post_init__(self) -> None:
        if not isinstance(self.encoder, str) or not self.encoder:
            raise ValueError(f"encoder must be a timm model name such as 'resnet18', got {self.encoder!r}")
        if self.encoder not in timm.list_models():
            raise ValueError(f"encoder {self.encoder!r} is not a timm model; try 'resnet18' or 'resnet34'")


class PairEncoder(nn.Module):
    """timm ``features_only`` CNN on two images stacked along channels.

    ``forward(first [B, 3, H, W], second [B, 3, H, W]) -> list of [B, C_i, H_i, W_i]`` feature maps, finest first
    (strides 2, 4, 8, 16, 32 for a ResNet). Inputs are RGB in [0, 1], normalised as the ImageNet weights expect.
    """

    def __init__(self, config: PairEncoderConfig, where: str = "encoder") -> None:
        super().__init__()
        options = {}
        if config.pretrained is None:
            warn_random_encoder(f"the affiliation net {where}", config.encoder,
                                "the recipe key objective.encoder_weights (all three nets) or "
                                "objective.<net>_options.encoder.pretrained")
        else:
            options = {"pretrained": True, "pretrained_cfg_overlay": {"file": str(resolve_pretrained(config.pretrained))}}
        self.body = timm.create_model(config.encoder, features_only=True, in_chans=6, **options)
        self.channels: List[int] = list(self.body.feature_info.channels())
        mean = torch.tensor(self.body.pretrained_cfg.get("mean", (0.485, 0.456, 0.406)))
        std = torch.tensor(self.body.pretrained_cfg.get("std", (0.229, 0.224, 0.225)))
        self.register_buffer("mean", mean.repeat(2).view(1, 6, 1, 1), persistent=False)
        self.register_buffer("std", std.repeat(2).view(1, 6, 1, 1), persistent=False)

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> List[torch.Tensor]:
        stacked = (torch.cat([first, second], dim=1) - self.mean) / self.std
        return self.body(stacked)
