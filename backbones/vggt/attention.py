"""Transformer pieces shared by the DINOv2 patch embed, the aggregator and the camera head.

Pre-norm block ``x + ls1 * attn(norm1 x)``, then ``x + ls2 * mlp(norm2 x)``; attention through
``F.scaled_dot_product_attention`` with optional qk-norm (LayerNorm over head_dim, before RoPE) and 2D RoPE.
Module names follow the official checkpoint (``norm1``, ``attn.qkv``, ``attn.q_norm``, ``attn.proj``, ``ls1.gamma``,
``mlp.fc1``, ...).
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from .rope import RotaryEmbedding2D

__all__ = ["Attention", "Mlp", "LayerScale", "Block"]


class Mlp(nn.Module):
    """``fc1 -> GELU (exact) -> fc2``."""

    def __init__(self, in_features: int, hidden_features: int, out_features: Optional[int] = None,
                 bias: bool = True) -> None:
        super().__init__()
        self.fc1 = nn.Linear(in_features, hidden_features, bias=bias)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_features, out_features or in_features, bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class LayerScale(nn.Module):
    """Per-channel scale ``gamma`` (``[C]``)."""

    def __init__(self, dim: int, init_values: float) -> None:
        super().__init__()
        self.gamma = nn.Parameter(init_values * torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Attention(nn.Module):
    """Multi-head self-attention ``[N, T, C] -> [N, T, C]`` (softmax scale 1/sqrt(head_dim))."""

    def __init__(self, dim: int, num_heads: int, qkv_bias: bool = True, proj_bias: bool = True,
                 qk_norm: bool = False, rope: bool = False) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.q_norm = nn.LayerNorm(self.head_dim) if qk_norm else nn.Identity()
        self.k_norm = nn.LayerNorm(self.head_dim) if qk_norm else nn.Identity()
        self.proj = nn.Linear(dim, dim, bias=proj_bias)
        self.uses_rope = rope

    def forward(self, x: torch.Tensor, rope_tables: Optional[Tuple[torch.Tensor, ...]] = None) -> torch.Tensor:
        batch, tokens, dim = x.shape
        qkv = self.qkv(x).reshape(batch, tokens, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)
        q, k = self.q_norm(q), self.k_norm(k)
        if self.uses_rope and rope_tables is not None:
            q = RotaryEmbedding2D.apply(q, rope_tables)
            k = RotaryEmbedding2D.apply(k, rope_tables)
        x = F.scaled_dot_product_attention(q, k, v)
        return self.proj(x.transpose(1, 2).reshape(batch, tokens, dim))


class Block(nn.Module):
    """Pre-norm transformer block; ``init_values`` None or 0 means no LayerScale (and no ``ls*`` keys)."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0, qkv_bias: bool = True,
                 proj_bias: bool = True, ffn_bias: bool = True, init_values: Optional[float] = None,
                 qk_norm: bool = False, rope: bool = False, norm_eps: float = 1e-5) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=norm_eps)
        self.attn = Attention(dim, num_heads, qkv_bias=qkv_bias, proj_bias=proj_bias, qk_norm=qk_norm, rope=rope)
        self.ls1 = LayerScale(dim, init_values) if init_values else nn.Identity()
        self.norm2 = nn.LayerNorm(dim, eps=norm_eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), bias=ffn_bias)
        self.ls2 = LayerScale(dim, init_values) if init_values else nn.Identity()

    def forward(self, x: torch.Tensor, rope_tables: Optional[Tuple[torch.Tensor, ...]] = None) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x), rope_tables))
        return x + self.ls2(self.mlp(self.norm2(x)))
