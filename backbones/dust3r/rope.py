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
    """Cos and signed sin tables ``[N, head_dim]`` for ``positions [N, 2]`` (y, x).

    The sin table carries the sign of ``rotate_half`` (its first quarter of each half is negated), so that
    ``apply_rope`` only has to swap the two quarters of each half.
    """
    half = head_dim // 2
    inv_freq = f0 / (base ** (torch.arange(0, half, 2, device=positions.device).float() / half))
    angles = positions.float()[:, :, None] * inv_freq  # [N, 2, half/2], float32 like the official code
    angles = torch.cat((angles, angles), dim=-1).to(dtype)  # [N, 2, half]
    cos, sin = angles.cos(), angles.sin()
    sign = torch.ones(half, device=positions.device, dtype=dtype)
    sign[: half // 2] = -1
    return cos.flatten(-2), (sin * sign).flatten(-2)


def apply_rope(tokens: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate ``tokens [..., N, d]`` with tables ``[N, d]`` from :func:`rope_tables`."""
    quarter = tokens.shape[-1] // 4
    swapped = tokens.unflatten(-1, (2, 2, quarter)).flip(-2).flatten(-3)
    return tokens * cos + swapped * sin


class RoPE2D(nn.Module):
    """2D RoPE with base ``base`` (``'RoPE100'`` -> 100), caching its tables per grid, head size, device, dtype.

    ``forward(tokens [..., h*w, d], grid=(h, w))`` rotates every token of a row-major ``h x w`` grid.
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

    def forward(self, tokens: torch.Tensor, grid: Tuple[int, int]) -> torch.Tensor:
        cos, sin = self.tables(grid, tokens.shape[-1], tokens.device, tokens.dtype)
        return apply_rope(tokens, cos, sin)

    def extra_repr(self) -> str:
        return f"base={self.base}"
