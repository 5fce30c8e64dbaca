"""The CroCo / DUSt3R transformer blocks, with the official module names (so state dicts load as they are).

Tokens are ``[B, N, C]`` over a row-major ``grid = (h, w)`` of patches (``N = h * w``). Attention uses
``scaled_dot_product_attention``; RoPE2D rotates queries and keys, never values.
"""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F
from torch import nn

from .rope import RoPE2D

__all__ = ["PatchEmbed", "Mlp", "Attention", "CrossAttention", "EncoderBlock", "DecoderBlock", "LAYER_NORM_EPS"]

LAYER_NORM_EPS = 1e-6


def layer_norm(dim: int) -> nn.LayerNorm:
    return nn.LayerNorm(dim, eps=LAYER_NORM_EPS)


class PatchEmbed(nn.Module):
    """``images [B, 3, H, W] -> tokens [B, H/p * W/p, D]`` with a stride-p convolution (no norm, no position)."""

    def __init__(self, patch_size: int, embed_dim: int, in_chans: int = 3) -> None:
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, images: torch.Tensor) -> Tuple[torch.Tensor, Tuple[int, int]]:
        tokens = self.proj(images)
        grid = tuple(tokens.shape[-2:])
        return tokens.flatten(2).transpose(1, 2), grid


class Mlp(nn.Module):
    """``fc1 -> exact GELU -> fc2``."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


def _merge_heads(x: torch.Tensor) -> torch.Tensor:
    """``[B, heads, N, hd] -> [B, N, heads * hd]``."""
    return x.transpose(1, 2).flatten(2)


class Attention(nn.Module):
    """Self-attention with a fused ``qkv`` projection ([q | k | v] features, each split into heads in order)."""

    def __init__(self, dim: int, num_heads: int, rope: RoPE2D) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)
        self.rope = rope

    def forward(self, x: torch.Tensor, grid: Tuple[int, int]) -> torch.Tensor:
        batch, tokens, dim = x.shape
        qkv = self.qkv(x).view(batch, tokens, 3, self.num_heads, dim // self.num_heads)
        # Rotate q and k together, keeping the token-major layout [B, N, 2, heads, hd]: attention then returns
        # token-major output, so merging the heads is a view, not a copy.
        query, key = self.rope(qkv[:, :, :2], grid, token_dim=1).permute(2, 0, 3, 1, 4).unbind(0)
        out = F.scaled_dot_product_attention(query, key, qkv[:, :, 2].transpose(1, 2))
        return self.proj(_merge_heads(out))


class CrossAttention(nn.Module):
    """Attention from ``query`` tokens to another view's ``key = value`` tokens (separate projections)."""

    def __init__(self, dim: int, num_heads: int, rope: RoPE2D) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.projq = nn.Linear(dim, dim)
        self.projk = nn.Linear(dim, dim)
        self.projv = nn.Linear(dim, dim)
        self.proj = nn.Linear(dim, dim)
        self.rope = rope

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, N, C] -> [B, N, heads, hd]`` (a view; token-major as in :class:`Attention`)."""
        return x.unflatten(-1, (self.num_heads, -1))

    def _queries_keys(self, query: torch.Tensor, context: torch.Tensor, query_grid: Tuple[int, int],
                      context_grid: Tuple[int, int]) -> Tuple[torch.Tensor, torch.Tensor]:
        """Rotated ``q [B, heads, N, hd]`` and ``k [B, heads, M, hd]``."""
        q = self.rope(self._heads(self.projq(query)), query_grid, token_dim=1).transpose(1, 2)
        k = self.rope(self._heads(self.projk(context)), context_grid, token_dim=1).transpose(1, 2)
        return q, k

    def forward(self, query: torch.Tensor, context: torch.Tensor, query_grid: Tuple[int, int],
                context_grid: Tuple[int, int]) -> torch.Tensor:
        q, k = self._queries_keys(query, context, query_grid, context_grid)
        v = self._heads(self.projv(context)).transpose(1, 2)
        return self.proj(_merge_heads(F.scaled_dot_product_attention(q, k, v)))

    def attention_logits(self, query: torch.Tensor, context: torch.Tensor, query_grid: Tuple[int, int],
                         context_grid: Tuple[int, int]) -> torch.Tensor:
        """The scaled scores ``[B, heads, N, M]`` whose softmax over M is what ``forward`` attends with."""
        q, k = self._queries_keys(query, context, query_grid, context_grid)
        return q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5


class EncoderBlock(nn.Module):
    """Pre-norm ViT block: ``x += attn(norm1(x)); x += mlp(norm2(x))``."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float, rope: RoPE2D) -> None:
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = Attention(dim, num_heads, rope)
        self.norm2 = layer_norm(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor, grid: Tuple[int, int]) -> torch.Tensor:
        x = x + self.attn(self.norm1(x), grid)
        return x + self.mlp(self.norm2(x))


class DecoderBlock(nn.Module):
    """CroCo decoder block: self-attention, cross-attention to the other view's (``norm_y``-ed) tokens, MLP."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float, rope: RoPE2D, norm_other: bool = True) -> None:
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = Attention(dim, num_heads, rope)
        self.cross_attn = CrossAttention(dim, num_heads, rope)
        self.norm2 = layer_norm(dim)
        self.norm3 = layer_norm(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.norm_y = layer_norm(dim) if norm_other else nn.Identity()

    def forward(self, x: torch.Tensor, other: torch.Tensor, grid: Tuple[int, int],
                other_grid: Tuple[int, int]) -> torch.Tensor:
        """``x [B, N, C]`` of this view, ``other [B, M, C]`` of the other view -> the new ``x``."""
        x = x + self.attn(self.norm1(x), grid)
        other = self.norm_y(other)
        x = x + self.cross_attn(self.norm2(x), other, grid, other_grid)
        return x + self.mlp(self.norm3(x))
