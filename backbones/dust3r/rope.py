"""2D rotary position embedding (RoPE2D) of the CroCo / DUSt3R ViTs, vectorised, with cached tables.

Convention (the official one): a head vector of size d is split into halves; the first half is rotated by the
token's row y, the second by its column x. Inside a half of size h the frequencies are
``f_j = F0 / base^(2j / h)``, the angle table is ``[pos * f, pos * f]`` (length h) and element j pairs with
element j + h/2 ("rotate half"): ``out = t * cos + rotate_half(t) * sin``. Angles are computed in float32 and
only then cast to the working dtype, as the official code does (this matters at float64 precision).
"""

from __future__ import annotations

from typing import Dict, Tuple

import torch
from torch import nn

__all__ = ["RoPE2D", "grid_positions", "rope_tables", "apply_rope"]


def grid_positions(height: int, width: int, device: torch.device = None) -> torch.Tensor:
    """Token positions ``[h*w, 2]`` int64 as (row y, column x), row-major."""
    rows = torch.arange(height, device=device)
    cols = torch.arange(width, device=device)
    return torch.cartesian_prod(rows, cols)


def rope_tables(positions: torch.Tensor, head_dim: int, base: float, dtype: torch.dtype,
                f0: float = 1.0) -> Tuple[torch.Tensor, torch.Tensor]:
    """Cos and sin tables ``[N, 2, head_dim // 4]`` for ``positions [N, 2]`` (y, x).

    The official angle table of a half is ``[angles, angles]``; both quarters see the same angles, so one copy
    per axis is kept. Angles are computed in float32 and then cast to ``dtype``.
    """
    half = head_dim // 2
    inv_freq = f0 / (base ** (torch.arange(0, half, 2, device=positions.device).float() / half))
    angles = (positions.float()[:, :, None] * inv_freq).to(dtype)  # [N, 2, head_dim / 4]
    return angles.cos(), angles.sin()


def _rotate(tokens: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """``t * cos + rotate_half(t) * sin`` per half, written quarter by quarter into one output (no temporaries).

    ``cos`` and ``sin`` are ``[N, 1, ..., 1, 2, d/4]`` tables, broadcast against ``tokens [..., N, ..., d]``.

    With quarters (a, b) of a half: ``(a cos - b sin, b cos + a sin)``, a rotation of each pair (a_j, b_j).
    """
    quarters = tokens.unflatten(-1, (2, 2, cos.shape[-1]))  # [..., N, ..., axis, quarter, d/4]
    first, second = quarters[..., 0, :], quarters[..., 1, :]
    out = torch.empty_like(quarters)
    out_first, out_second = out[..., 0, :], out[..., 1, :]
    torch.mul(first, cos, out=out_first)
    out_first.addcmul_(second, sin, value=-1)
    torch.mul(second, cos, out=out_second)
    out_second.addcmul_(first, sin)
    return out.flatten(-3)


class _Rotation(torch.autograd.Function):
    """RoPE as an autograd function: the gradient of a rotation is the rotation by the opposite angle."""

    @staticmethod
    def forward(ctx, tokens, cos, sin):
        ctx.save_for_backward(cos, sin)
        return _rotate(tokens, cos, sin)

    @staticmethod
    def backward(ctx, grad):
        cos, sin = ctx.saved_tensors
        return _rotate(grad, cos, -sin), None, None


def apply_rope(tokens: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor, token_dim: int = -2) -> torch.Tensor:
    """Rotate ``tokens`` (token axis ``token_dim``, head vectors last) with tables ``[N, 2, d/4]``.

    The output is laid out like a contiguous tensor of ``tokens``' shape, whatever ``tokens``' strides.
    """
    between = tokens.dim() + token_dim if token_dim < 0 else token_dim
    broadcast = (1,) * (tokens.dim() - between - 2)
    shape = (cos.shape[0], *broadcast, *cos.shape[1:])
    return _Rotation.apply(tokens, cos.view(shape), sin.view(shape))


class RoPE2D(nn.Module):
    """2D RoPE with base ``base`` (``'RoPE100'`` -> 100), caching its tables per grid, head size, device, dtype.

    ``forward(tokens [..., h*w, d], grid=(h, w))`` rotates every token of a row-major ``h x w`` grid;
    ``token_dim`` says where the token axis is when it is not second to last (e.g. ``[B, N, heads, d]``).
    """

    def __init__(self, base: float = 100.0, f0: float = 1.0) -> None:
        super().__init__()
        self.base = base
        self.f0 = f0
        self._cache: Dict[tuple, Tuple[torch.Tensor, torch.Tensor]] = {}

    def tables(self, grid: Tuple[int, int], head_dim: int, device: torch.device,
               dtype: torch.dtype) -> Tuple[torch.Tensor, torch.Tensor]:
        key = (tuple(grid), head_dim, device, dtype)
        if key not in self._cache:
            # Normal tensors even when first called under inference_mode, so training can reuse them.
            with torch.inference_mode(False):
                positions = grid_positions(*grid, device=device)
                self._cache[key] = rope_tables(positions, head_dim, self.base, dtype, self.f0)
        return self._cache[key]

    def forward(self, tokens: torch.Tensor, grid: Tuple[int, int], token_dim: int = -2) -> torch.Tensor:
        cos, sin = self.tables(grid, tokens.shape[-1], tokens.device, tokens.dtype)
        return apply_rope(tokens, cos, sin, token_dim)

    def extra_repr(self) -> str:
        return f"base={self.base}"
