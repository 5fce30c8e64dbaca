"""MASt3R's ``catmlp+dpt`` head: DUSt3R's DPT head for points and confidence, plus an MLP for local descriptors.

``head_local_features`` (``fc1`` -> exact GELU -> ``fc2``) reads the encoder tokens and the ``dec_norm``-ed last
decoder tokens concatenated on channels, ``[B, h*w, enc + dec]``, and gives ``(desc_dim + two_confs) * p * p``
values per token, pixel-shuffled to ``[B, desc_dim + two_confs, H, W]`` after the DPT's 4 channels.
"""

from __future__ import annotations

from typing import Dict, Sequence, Tuple

import torch
import torch.nn.functional as F

from ..dust3r.heads import OUTPUT_CHANNELS, DPTHead, dense_conf
from ..vggt.attention import Mlp
from .config import Mast3rConfig

__all__ = ["LocalFeatureDPTHead", "HIDDEN_FACTOR"]

HIDDEN_FACTOR = 4  # the MLP's hidden width over its input width (official hidden_dim_factor)


class LocalFeatureDPTHead(DPTHead):
    """``dpt.*`` then ``head_local_features.*`` (the official key order); outputs ``pts3d``, ``conf``, ``desc``
    ``[B, H, W, desc_dim]`` (unit L2 norm) and ``desc_conf`` ``[B, H, W]``."""

    def __init__(self, config: Mast3rConfig) -> None:
        super().__init__(config)
        width = config.enc_embed_dim + config.dec_embed_dim
        self.patch_size = config.patch_size
        self.desc_dim = config.desc_dim
        self.two_confs = config.two_confs
        self.desc_conf_mode = config.effective_desc_conf_mode
        self.head_local_features = Mlp(width, HIDDEN_FACTOR * width,
                                       (self.desc_dim + self.two_confs) * self.patch_size ** 2)

    def raw(self, tokens: Sequence[torch.Tensor], image_size: Tuple[int, int]) -> torch.Tensor:
        """``[B, 4 + desc_dim + two_confs, H, W]``: the DPT maps, then the pixel-shuffled MLP output."""
        dpt = self.dpt(tokens, image_size)
        local = self.head_local_features(torch.cat((tokens[0], tokens[-1]), dim=-1))
        grid = (image_size[0] // self.patch_size, image_size[1] // self.patch_size)
        local = F.pixel_shuffle(local.transpose(-1, -2).unflatten(-1, grid), self.patch_size)
        return torch.cat((dpt, local), dim=1)

    def postprocess(self, raw: torch.Tensor) -> Dict[str, torch.Tensor]:
        result = super().postprocess(raw[:, :OUTPUT_CHANNELS])
        maps = raw[:, OUTPUT_CHANNELS:].permute(0, 2, 3, 1)
        # L2 over the descriptor channels; the tiny eps only keeps an all-zero vector from giving NaN.
        result["desc"] = F.normalize(maps[..., :self.desc_dim], dim=-1, eps=1e-30)
        if self.two_confs:
            result["desc_conf"] = dense_conf(maps[..., self.desc_dim], self.desc_conf_mode)
        else:
            result["desc_conf"] = result["conf"].clone()
        return result
