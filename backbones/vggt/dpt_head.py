"""The DPT heads of VGGT (depth, world points, and the track head's feature extractor).

For each of 4 aggregator layers: the patch tokens, a shared LayerNorm ``norm``, a ``(H/14, W/14)`` map, a 1x1
conv ``projects.i``, the sinusoidal UV embedding (if ``pos_embed``), and ``resize_layers.i`` (ConvTranspose x4,
x2, identity, 3x3 stride-2 conv). Then ``scratch.layerK_rn``, fusion ``refinenet4 -> refinenet1`` (bilinear,
align_corners=True), ``output_conv1``, a bilinear resize to ``(h*14, w*14) / down_ratio``, the UV embedding
again, and ``output_conv2`` with the activations (or, ``feature_only``, the features).

Trap kept on purpose: the residual conv units apply an in-place ReLU to their input in the official code, so
the skip path adds ``relu(x)``: ``out = relu(x) + conv2(relu(conv1(relu(x))))``.
"""

from __future__ import annotations

from dataclasses import fields
from typing import List, Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import nn

from .config import DPTLayout

__all__ = ["DPTHead", "activate_head", "uv_embedding", "interpolate_bilinear"]

# F.interpolate fails beyond this many output elements (int32 indexing); larger batches are split.
_INTERPOLATE_LIMIT = 1610612736


def interpolate_bilinear(x: torch.Tensor, size: Tuple[int, int]) -> torch.Tensor:
    """``[N, C, h, w] -> [N, C, *size]`` bilinear with align_corners=True, split over N when very large."""
    elements = size[0] * size[1] * x.shape[0] * x.shape[1]
    if elements > _INTERPOLATE_LIMIT:
        chunks = torch.chunk(x, elements // _INTERPOLATE_LIMIT + 1, dim=0)
        return torch.cat([F.interpolate(c, size=size, mode="bilinear", align_corners=True) for c in chunks], dim=0)
    return F.interpolate(x, size=size, mode="bilinear", align_corners=True)


def _sincos(values: torch.Tensor, dim: int, omega_0: float) -> torch.Tensor:
    """``[M] -> [M, dim]`` ``[sin(v * w), cos(v * w)]`` with ``w_j = omega_0^(-j / (dim/2))``, computed in float64
    (float32 on MPS) and returned as float32, like upstream."""
    dtype = torch.float32 if values.device.type == "mps" else torch.float64
    omega = torch.arange(dim // 2, dtype=dtype, device=values.device) / (dim / 2.0)
    omega = 1.0 / omega_0 ** omega
    angles = torch.outer(values.reshape(-1).to(dtype), omega)
    return torch.cat([angles.sin(), angles.cos()], dim=1).float()


def uv_embedding(height: int, width: int, channels: int, aspect_ratio: float, dtype: torch.dtype,
                 device: torch.device, omega_0: float = 100.0) -> torch.Tensor:
    """``[channels, height, width]`` sinusoidal embedding of a UV grid whose spans follow ``aspect_ratio`` (W/H)
    normalised by the diagonal; x takes the first half of the channels, y the second."""
    diagonal = (aspect_ratio ** 2 + 1.0) ** 0.5
    span_x, span_y = aspect_ratio / diagonal, 1.0 / diagonal
    xs = torch.linspace(-span_x * (width - 1) / width, span_x * (width - 1) / width, steps=width, dtype=dtype,
                        device=device)
    ys = torch.linspace(-span_y * (height - 1) / height, span_y * (height - 1) / height, steps=height, dtype=dtype,
                        device=device)
    grid_x, grid_y = torch.meshgrid(xs, ys, indexing="xy")
    embedding = torch.cat([_sincos(grid_x, channels // 2, omega_0), _sincos(grid_y, channels // 2, omega_0)], dim=-1)
    return embedding.view(height, width, channels).permute(2, 0, 1)


def _activate_points(values: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "norm_exp":
        norm = values.norm(dim=-1, keepdim=True).clamp(min=1e-8)
        return values / norm * torch.expm1(norm)
    if kind == "norm":
        return values / values.norm(dim=-1, keepdim=True)
    if kind == "exp":
        return values.exp()
    if kind == "relu":
        return F.relu(values)
    if kind == "inv_log":
        return torch.sign(values) * torch.expm1(values.abs())
    if kind == "xy_inv_log":
        xy, z = values.split([2, 1], dim=-1)
        z = torch.sign(z) * torch.expm1(z.abs())
        return torch.cat([xy * z, z], dim=-1)
    if kind == "sigmoid":
        return torch.sigmoid(values)
    if kind == "linear":
        return values
    raise ValueError(f"unknown DPT activation {kind!r}")


def activate_head(out: torch.Tensor, activation: str, conf_activation: str) -> Tuple[torch.Tensor, torch.Tensor]:
    """``[N, D, H, W]`` -> values ``[N, H, W, D-1]`` and confidence ``[N, H, W]`` (last channel)."""
    fmap = out.permute(0, 2, 3, 1)
    values, conf = _activate_points(fmap[..., :-1], activation), fmap[..., -1]
    if conf_activation == "expp1":
        return values, 1 + conf.exp()
    if conf_activation == "expp0":
        return values, conf.exp()
    if conf_activation == "sigmoid":
        return values, torch.sigmoid(conf)
    raise ValueError(f"unknown DPT confidence activation {conf_activation!r}")


class ResidualConvUnit(nn.Module):
    """``relu(x) + conv2(relu(conv1(relu(x))))`` (the official in-place ReLU makes the skip ``relu(x)``)."""

    def __init__(self, features: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(features, features, kernel_size=3, stride=1, padding=1, bias=True)
        self.conv2 = nn.Conv2d(features, features, kernel_size=3, stride=1, padding=1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(x)
        return x + self.conv2(F.relu(self.conv1(x)))


class FeatureFusionBlock(nn.Module):
    """``out_conv(resize(unit2(x + unit1(skip))))``; ``refinenet4`` has no skip (no ``resConfUnit1``)."""

    def __init__(self, features: int, has_residual: bool = True) -> None:
        super().__init__()
        self.out_conv = nn.Conv2d(features, features, kernel_size=1, stride=1, padding=0, bias=True)
        if has_residual:
            self.resConfUnit1 = ResidualConvUnit(features)
        self.has_residual = has_residual
        self.resConfUnit2 = ResidualConvUnit(features)

    def forward(self, x: torch.Tensor, skip: Optional[torch.Tensor] = None,
                size: Optional[Tuple[int, int]] = None) -> torch.Tensor:
        if self.has_residual:
            x = x + self.resConfUnit1(skip)
        x = self.resConfUnit2(x)
        size = size if size is not None else (x.shape[-2] * 2, x.shape[-1] * 2)
        return self.out_conv(interpolate_bilinear(x, size))


class DPTHead(nn.Module):
    """A DPT head with the official key names.

    Args:
        dim_in: token width (2C).
        patch_size: the ViT patch size.
        output_dim: output channels before activation (values + 1 confidence).
        activation, conf_activation: see :func:`activate_head`.
        features: fusion width.
        out_channels: the 4 projection widths.
        intermediate_layer_idx: the 4 aggregator layers read.
        pos_embed: add the UV embedding.
        feature_only: return the ``[B, S, features, H', W']`` features (track head).
        down_ratio: output resolution divisor.
    """

    def __init__(self, dim_in: int, patch_size: int = 14, output_dim: int = 4, activation: str = "inv_log",
                 conf_activation: str = "expp1", features: int = 256,
                 out_channels: Sequence[int] = (256, 512, 1024, 1024),
                 intermediate_layer_idx: Sequence[int] = (4, 11, 17, 23), pos_embed: bool = True,
                 feature_only: bool = False, down_ratio: int = 1) -> None:
        super().__init__()
        self.patch_size = patch_size
        self.activation, self.conf_activation = activation, conf_activation
        self.pos_embed, self.feature_only, self.down_ratio = pos_embed, feature_only, down_ratio
        self.intermediate_layer_idx = list(intermediate_layer_idx)
        self.norm = nn.LayerNorm(dim_in)
        self.projects = nn.ModuleList([nn.Conv2d(dim_in, oc, kernel_size=1) for oc in out_channels])
        self.resize_layers = nn.ModuleList([
            nn.ConvTranspose2d(out_channels[0], out_channels[0], kernel_size=4, stride=4, padding=0),
            nn.ConvTranspose2d(out_channels[1], out_channels[1], kernel_size=2, stride=2, padding=0),
            nn.Identity(),
            nn.Conv2d(out_channels[3], out_channels[3], kernel_size=3, stride=2, padding=1),
        ])
        self.scratch = nn.Module()
        for level, channels in enumerate(out_channels, start=1):
            setattr(self.scratch, f"layer{level}_rn",
                    nn.Conv2d(channels, features, kernel_size=3, stride=1, padding=1, bias=False))
        self.scratch.refinenet1 = FeatureFusionBlock(features)
        self.scratch.refinenet2 = FeatureFusionBlock(features)
        self.scratch.refinenet3 = FeatureFusionBlock(features)
        self.scratch.refinenet4 = FeatureFusionBlock(features, has_residual=False)
        if feature_only:
            self.scratch.output_conv1 = nn.Conv2d(features, features, kernel_size=3, stride=1, padding=1)
        else:
            self.scratch.output_conv1 = nn.Conv2d(features, features // 2, kernel_size=3, stride=1, padding=1)
            self.scratch.output_conv2 = nn.Sequential(
                nn.Conv2d(features // 2, 32, kernel_size=3, stride=1, padding=1), nn.ReLU(),
                nn.Conv2d(32, output_dim, kernel_size=1, stride=1, padding=0))

    @classmethod
    def from_config(cls, config: DPTLayout, dim_in: int, patch_size: int) -> "DPTHead":
        """The head a :class:`~geoadapt.backbones.vggt.config.DPTLayout` section describes (``dim_in`` given apart
        because the feature extractor's section has none)."""
        settings = {item.name: getattr(config, item.name) for item in fields(config) if item.name != "dim_in"}
        return cls(dim_in=dim_in, patch_size=patch_size, **settings)

    def _add_uv(self, x: torch.Tensor, image_hw: Tuple[int, int], ratio: float = 0.1) -> torch.Tensor:
        height, width = image_hw
        embedding = uv_embedding(x.shape[-2], x.shape[-1], x.shape[1], width / height, x.dtype, x.device)
        return x + ratio * embedding[None]

    def forward(self, layers: List[torch.Tensor], images: torch.Tensor, patch_start_idx: int,
                frames_chunk_size: Optional[int] = 8) -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor]]:
        """``layers`` from the aggregator, ``images [B, S, 3, H, W]``.

        Returns:
            ``feature_only``: ``[B, S, features, H', W']``; otherwise values ``[B, S, H', W', D-1]`` and confidence
            ``[B, S, H', W']``, with ``(H', W') = (h*14, w*14) / down_ratio``. Frames are processed
            ``frames_chunk_size`` at a time (None: all at once) to bound memory.
        """
        frames = images.shape[1]
        if not frames_chunk_size or frames_chunk_size >= frames:
            return self._forward_frames(layers, images.shape[-2:], patch_start_idx, 0, frames)
        chunks = [self._forward_frames(layers, images.shape[-2:], patch_start_idx, start,
                                       min(start + frames_chunk_size, frames))
                  for start in range(0, frames, frames_chunk_size)]
        if self.feature_only:
            return torch.cat(chunks, dim=1)
        return torch.cat([c[0] for c in chunks], dim=1), torch.cat([c[1] for c in chunks], dim=1)

    def _forward_frames(self, layers: List[torch.Tensor], image_hw: Tuple[int, int], patch_start_idx: int,
                        start: int, stop: int):
        height, width = image_hw
        patch_h, patch_w = height // self.patch_size, width // self.patch_size
        maps = []
        for level, layer_index in enumerate(self.intermediate_layer_idx):
            tokens = layers[layer_index][:, start:stop, patch_start_idx:]
            batch, frames = tokens.shape[:2]
            x = self.norm(tokens.reshape(batch * frames, -1, tokens.shape[-1]))
            x = x.permute(0, 2, 1).reshape(x.shape[0], x.shape[-1], patch_h, patch_w)
            x = self.projects[level](x)
            if self.pos_embed:
                x = self._add_uv(x, image_hw)
            maps.append(self.resize_layers[level](x))
        out = self._fuse(maps)
        out = interpolate_bilinear(out, (int(patch_h * self.patch_size / self.down_ratio),
                                         int(patch_w * self.patch_size / self.down_ratio)))
        if self.pos_embed:
            out = self._add_uv(out, image_hw)
        if self.feature_only:
            return out.view(batch, frames, *out.shape[1:])
        values, conf = activate_head(self.scratch.output_conv2(out), self.activation, self.conf_activation)
        return values.view(batch, frames, *values.shape[1:]), conf.view(batch, frames, *conf.shape[1:])

    def _fuse(self, maps: List[torch.Tensor]) -> torch.Tensor:
        scratch = self.scratch
        level_1, level_2, level_3, level_4 = (getattr(scratch, f"layer{i}_rn")(m) for i, m in enumerate(maps, 1))
        out = scratch.refinenet4(level_4, size=level_3.shape[2:])
        out = scratch.refinenet3(out, level_3, size=level_2.shape[2:])
        out = scratch.refinenet2(out, level_2, size=level_1.shape[2:])
        out = scratch.refinenet1(out, level_1)
        return scratch.output_conv1(out)
