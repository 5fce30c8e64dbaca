"""The frame encoder of the aggregator: a DINOv2-style ViT with register tokens, or a bare patch conv.

Key names follow the official checkpoint under ``aggregator.patch_embed.``: ``cls_token``, ``pos_embed``,
``register_tokens``, ``mask_token`` (kept for checkpoint compatibility, never used), ``patch_embed.proj``,
``blocks.N.*`` and ``norm``.
"""

from __future__ import annotations

import math
from typing import Any, Dict

import torch
import torch.nn.functional as F
from torch import nn

from .attention import Block
from .config import PatchEmbedConfig

__all__ = ["PatchEmbed", "DinoViT", "build_patch_embed", "interpolate_pos_embed"]


class PatchEmbed(nn.Module):
    """``[N, 3, H, W] -> [N, (H/p)*(W/p), C]``: a ``p x p`` stride-``p`` conv ``proj``."""

    def __init__(self, patch_size: int, embed_dim: int, in_chans: int = 3) -> None:
        super().__init__()
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.proj(images).flatten(2).transpose(1, 2)


def interpolate_pos_embed(pos_embed: torch.Tensor, grid: tuple, antialias: bool, offset: float) -> torch.Tensor:
    """Resize a square ``[1, 1 + M*M, C]`` position table (cls entry first) to ``grid = (h, w)``.

    Bicubic, in float32, with ``antialias`` (PyTorch's antialiased bicubic is a different kernel from the plain
    one, even when upsampling); with ``offset == 0`` the output size is given explicitly, otherwise as the
    scale factors ``(h + offset) / M`` and ``(w + offset) / M`` (DINOv2's historical kludge).

    Returns:
        ``[1, 1 + h*w, C]`` in the table's dtype.
    """
    dtype = pos_embed.dtype
    table = pos_embed.float()
    cls_entry, patches = table[:, :1], table[:, 1:]
    side = int(math.sqrt(patches.shape[1]))
    dim = table.shape[-1]
    height, width = grid
    size_args: Dict[str, Any]
    if offset:
        size_args = {"scale_factor": ((height + offset) / side, (width + offset) / side)}
    else:
        size_args = {"size": (height, width)}
    patches = F.interpolate(patches.reshape(1, side, side, dim).permute(0, 3, 1, 2), mode="bicubic",
                            antialias=antialias, **size_args)
    patches = patches.permute(0, 2, 3, 1).reshape(1, -1, dim)
    return torch.cat((cls_entry, patches), dim=1).to(dtype)


class DinoViT(nn.Module):
    """DINOv2 ViT with registers: ``[N, 3, H, W]`` (normalised) -> patch tokens ``[N, h*w, C]`` after ``norm``.

    Tokens are ``[cls, registers, patches]``; the position table (with a cls entry, none for registers) is
    resized to the patch grid unless the input is square with exactly the table's grid.
    """

    def __init__(self, img_size: int, patch_size: int, embed_dim: int, depth: int, num_heads: int,
                 mlp_ratio: float, num_register_tokens: int, qkv_bias: bool, proj_bias: bool, ffn_bias: bool,
                 qk_norm: bool, init_values: float, interpolate_antialias: bool, interpolate_offset: float,
                 layernorm_eps: float) -> None:
        super().__init__()
        grid = img_size // patch_size
        self.patch_size = patch_size
        self.num_register_tokens = num_register_tokens
        self.interpolate_antialias = interpolate_antialias
        self.interpolate_offset = interpolate_offset
        self.patch_embed = PatchEmbed(patch_size, embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, grid * grid + 1, embed_dim))
        self.register_tokens = (nn.Parameter(torch.zeros(1, num_register_tokens, embed_dim))
                                if num_register_tokens else None)
        self.blocks = nn.ModuleList([
            Block(embed_dim, num_heads, mlp_ratio, qkv_bias=qkv_bias, proj_bias=proj_bias, ffn_bias=ffn_bias,
                  init_values=init_values, qk_norm=qk_norm, norm_eps=layernorm_eps)
            for _ in range(depth)])
        self.norm = nn.LayerNorm(embed_dim, eps=layernorm_eps)
        # In the official state dict, unused here (DINOv2 masked-image training); frozen like upstream.
        self.mask_token = nn.Parameter(torch.zeros(1, embed_dim), requires_grad=False)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)
        if self.register_tokens is not None:
            nn.init.normal_(self.register_tokens, std=1e-6)
        self.gradient_checkpointing = False

    def position_table(self, height: int, width: int) -> torch.Tensor:
        """``[1, 1 + h*w, C]``: the position table for an ``H x W`` input (cls entry first)."""
        grid = (height // self.patch_size, width // self.patch_size)
        table_patches = self.pos_embed.shape[1] - 1
        if grid[0] * grid[1] == table_patches and height == width:
            return self.pos_embed
        return interpolate_pos_embed(self.pos_embed, grid, self.interpolate_antialias, self.interpolate_offset)

    def forward_features(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        """The official output dict: ``x_norm_clstoken [N, C]``, ``x_norm_regtokens [N, R, C]``,
        ``x_norm_patchtokens [N, h*w, C]``, ``x_prenorm [N, 1+R+h*w, C]`` and the position table used,
        ``pos_embed_interpolated [1, 1+h*w, C]``."""
        x = self.patch_embed(images)
        x = torch.cat((self.cls_token.expand(x.shape[0], -1, -1), x), dim=1)
        table = self.position_table(*images.shape[-2:])
        x = x + table
        if self.register_tokens is not None:
            x = torch.cat((x[:, :1], self.register_tokens.expand(x.shape[0], -1, -1), x[:, 1:]), dim=1)
        for block in self.blocks:
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                x = torch.utils.checkpoint.checkpoint(block, x, use_reentrant=False)
            else:
                x = block(x)
        normed = self.norm(x)
        first_patch = 1 + self.num_register_tokens
        return {"x_norm_clstoken": normed[:, 0], "x_norm_regtokens": normed[:, 1:first_patch],
                "x_norm_patchtokens": normed[:, first_patch:], "x_prenorm": x, "pos_embed_interpolated": table}

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_features(images)["x_norm_patchtokens"]


def build_patch_embed(config: PatchEmbedConfig, img_size: int, patch_size: int) -> nn.Module:
    """The frame encoder described by the ``patch_embed`` section of a :class:`VGGTConfig`."""
    if config.type == "conv":
        return PatchEmbed(patch_size, config.embed_dim)
    return DinoViT(img_size=img_size, patch_size=patch_size, embed_dim=config.embed_dim, depth=config.depth,
                   num_heads=config.num_heads, mlp_ratio=config.mlp_ratio,
                   num_register_tokens=config.num_register_tokens, qkv_bias=config.qkv_bias,
                   proj_bias=config.proj_bias, ffn_bias=config.ffn_bias, qk_norm=config.qk_norm,
                   init_values=config.init_values, interpolate_antialias=config.interpolate_antialias,
                   interpolate_offset=config.interpolate_offset, layernorm_eps=config.layernorm_eps)
