"""DUSt3R's prediction heads (linear and DPT) and their output post-processing, with the official names.

A head takes the list of decoder outputs ``[encoder tokens, block 1, ..., block L (dec_norm-ed)]`` (each
``[B, N, C]``) and the image size ``(H, W)``, and returns ``{'pts3d': [B, H, W, 3], 'conf': [B, H, W]}``.
"""

from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["dense_points", "dense_conf", "LinearHead", "DPTHead", "dpt_hooks", "build_head"]

OUTPUT_CHANNELS = 4  # x, y, z, confidence


def dense_points(xyz: torch.Tensor, mode: Tuple[str, float, float]) -> torch.Tensor:
    """Raw ``xyz [B, H, W, 3]`` -> points, for ``mode = (name, -inf, inf)``: exp scales the norm d to expm1(d)."""
    name = mode[0]
    if name == "linear":
        return xyz
    norm = xyz.norm(dim=-1, keepdim=True)
    direction = xyz / norm.clip(min=1e-8)
    if name == "square":
        return direction * norm.square()
    return direction * torch.expm1(norm)


def dense_conf(raw: torch.Tensor, mode: Tuple[str, float, float]) -> torch.Tensor:
    """Raw confidence ``[B, H, W]`` -> ``vmin + exp(raw)`` (clipped at vmax - vmin), or a scaled sigmoid."""
    name, vmin, vmax = mode
    if name == "exp":
        return vmin + raw.exp().clip(max=vmax - vmin)
    return (vmax - vmin) * torch.sigmoid(raw) + vmin


def dpt_hooks(dec_depth: int) -> Tuple[int, int, int, int]:
    """Indices into the head's token list that the DPT head taps: ``[0, L*2//4, L*3//4, L]``."""
    return 0, dec_depth * 2 // 4, dec_depth * 3 // 4, dec_depth


class _DenseHead(nn.Module):
    """Shared post-processing: ``[B, 4, H, W]`` raw maps -> ``pts3d`` and ``conf``."""

    def __init__(self, depth_mode, conf_mode) -> None:
        super().__init__()
        self.depth_mode = depth_mode
        self.conf_mode = conf_mode

    def raw(self, tokens: Sequence[torch.Tensor], image_size: Tuple[int, int]) -> torch.Tensor:
        """The ``[B, 4, H, W]`` maps before post-processing."""
        raise NotImplementedError

    def postprocess(self, raw: torch.Tensor) -> Dict[str, torch.Tensor]:
        maps = raw.permute(0, 2, 3, 1)
        return {"pts3d": dense_points(maps[..., :3], self.depth_mode), "conf": dense_conf(maps[..., 3], self.conf_mode)}

    def forward(self, tokens: Sequence[torch.Tensor], image_size: Tuple[int, int]) -> Dict[str, torch.Tensor]:
        return self.postprocess(self.raw(tokens, image_size))


class LinearHead(_DenseHead):
    """``proj``: Linear(dec_dim -> 4 * p * p) on the last tokens, then a pixel shuffle by p."""

    hooks = (-1,)

    def __init__(self, dec_dim: int, patch_size: int, depth_mode, conf_mode) -> None:
        super().__init__(depth_mode, conf_mode)
        self.patch_size = patch_size
        self.proj = nn.Linear(dec_dim, OUTPUT_CHANNELS * patch_size ** 2)

    def raw(self, tokens: Sequence[torch.Tensor], image_size: Tuple[int, int]) -> torch.Tensor:
        height, width = image_size
        features = self.proj(tokens[-1]).transpose(-1, -2)
        features = features.unflatten(-1, (height // self.patch_size, width // self.patch_size))
        return F.pixel_shuffle(features, self.patch_size)


class ResidualConvUnit(nn.Module):
    """``x + conv2(relu(conv1(relu(x))))``."""

    def __init__(self, features: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(features, features, 3, padding=1)
        self.conv2 = nn.Conv2d(features, features, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


def upsample2(x: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)


class FusionBlock(nn.Module):
    """``out = a (+ resConfUnit1(b)); out = resConfUnit2(out); out_conv(upsample x2 (align_corners) of out)``."""

    def __init__(self, features: int) -> None:
        super().__init__()
        self.out_conv = nn.Conv2d(features, features, 1)
        self.resConfUnit1 = ResidualConvUnit(features)
        self.resConfUnit2 = ResidualConvUnit(features)

    def forward(self, x: torch.Tensor, skip: torch.Tensor = None) -> torch.Tensor:
        if skip is not None:
            x = x + self.resConfUnit1(skip)
        return self.out_conv(upsample2(self.resConfUnit2(x)))


class Upsample2(nn.Module):
    """Bilinear x2 (align_corners=True) as a module, so ``head`` keeps the official Sequential indices."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return upsample2(x)


class Scratch(nn.Module):
    """``layer{1..4}_rn`` (also reachable as ``layer_rn.{0..3}``, as in the official state dicts) + refinenets."""

    def __init__(self, layer_dims: Sequence[int], features: int) -> None:
        super().__init__()
        for index, dim in enumerate(layer_dims, start=1):
            setattr(self, f"layer{index}_rn", nn.Conv2d(dim, features, 3, padding=1, bias=False))
        self.layer_rn = nn.ModuleList(getattr(self, f"layer{index}_rn") for index in range(1, len(layer_dims) + 1))
        for index in range(1, len(layer_dims) + 1):
            setattr(self, f"refinenet{index}", FusionBlock(features))
        self._register_load_state_dict_pre_hook(self._fill_aliases)

    def _fill_aliases(self, state_dict, prefix, *args) -> None:
        """Accept a state dict that holds only one of the two names of each ``layer_rn`` convolution."""
        for index in range(len(self.layer_rn)):
            named, listed = f"{prefix}layer{index + 1}_rn.weight", f"{prefix}layer_rn.{index}.weight"
            if named in state_dict and listed not in state_dict:
                state_dict[listed] = state_dict[named]
            elif listed in state_dict and named not in state_dict:
                state_dict[named] = state_dict[listed]


class DPT(nn.Module):
    """The dense prediction transformer decoder of DUSt3R (``DPTOutputAdapter_fix``), official names."""

    def __init__(self, hooks: Sequence[int], enc_dim: int, dec_dim: int, patch_size: int,
                 layer_dims: Sequence[int], feature_dim: int) -> None:
        super().__init__()
        self.hooks = tuple(hooks)
        self.patch_size = patch_size
        self.scratch = Scratch(layer_dims, feature_dim)
        last_dim = feature_dim // 2  # as the official create_dpt_head
        self.head = nn.Sequential(
            nn.Conv2d(feature_dim, feature_dim // 2, 3, padding=1),
            Upsample2(),
            nn.Conv2d(feature_dim // 2, last_dim, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(last_dim, OUTPUT_CHANNELS, 1),
        )
        token_dims = (enc_dim, dec_dim, dec_dim, dec_dim)
        d0, d1, d2, d3 = layer_dims
        self.act_postprocess = nn.ModuleList([
            nn.Sequential(nn.Conv2d(token_dims[0], d0, 1), nn.ConvTranspose2d(d0, d0, 4, stride=4)),
            nn.Sequential(nn.Conv2d(token_dims[1], d1, 1), nn.ConvTranspose2d(d1, d1, 2, stride=2)),
            nn.Sequential(nn.Conv2d(token_dims[2], d2, 1)),
            nn.Sequential(nn.Conv2d(token_dims[3], d3, 1), nn.Conv2d(d3, d3, 3, stride=2, padding=1)),
        ])

    def forward(self, tokens: Sequence[torch.Tensor], image_size: Tuple[int, int]) -> torch.Tensor:
        grid = (image_size[0] // self.patch_size, image_size[1] // self.patch_size)
        layers: List[torch.Tensor] = []
        for level, hook in enumerate(self.hooks):
            maps = tokens[hook].transpose(-1, -2).unflatten(-1, grid)
            layers.append(self.scratch.layer_rn[level](self.act_postprocess[level](maps)))
        l1, l2, l3, l4 = layers
        # With an odd grid side the stride-2 level rounds up, and its x2 upsample overshoots l3 by one.
        path = self.scratch.refinenet4(l4)[:, :, : l3.shape[2], : l3.shape[3]]
        path = self.scratch.refinenet3(path, l3)
        path = self.scratch.refinenet2(path, l2)
        path = self.scratch.refinenet1(path, l1)
        return self.head(path)


class DPTHead(_DenseHead):
    """``dpt``: the DPT decoder on the hooked tokens, giving ``[B, 4, H, W]`` raw maps, then post-processing."""

    def __init__(self, config) -> None:
        super().__init__(config.depth_mode, config.conf_mode)
        self.hooks = dpt_hooks(config.dec_depth)
        self.dpt = DPT(self.hooks, config.enc_embed_dim, config.dec_embed_dim, config.patch_size,
                       config.dpt_layer_dims, config.dpt_feature_dim)

    def raw(self, tokens: Sequence[torch.Tensor], image_size: Tuple[int, int]) -> torch.Tensor:
        return self.dpt(tokens, image_size)


def build_head(config) -> _DenseHead:
    """The head ``config.head_type`` describes (``config``: a :class:`~.config.Dust3rConfig`)."""
    if config.head_type == "dpt":
        return DPTHead(config)
    return LinearHead(config.dec_embed_dim, config.patch_size, config.depth_mode, config.conf_mode)
