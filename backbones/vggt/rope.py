"""2D rotary position embedding of the VGGT aggregator (base frequency 100, "rotate-half" form).

Within each attention head the first half of the channels is rotated by the token's row and the second half by
its column. Each half of ``d`` channels uses the inverse frequencies ``base^(-2j/d)``, ``j < d/2``, duplicated
(``[a, a]``), and ``x * cos + [-x2, x1] * sin``.
"""

from __future__ import annotations

from typing import Tuple

import torch
from torch import nn

__all__ = ["RotaryEmbedding2D", "patch_positions", "rotate_half"]


def patch_positions(batch: int, height: int, width: int, num_special: int, device: torch.device) -> torch.Tensor:
    """``[batch, num_special + height*width, 2]`` long (row, column) positions of a frame's tokens.

    Patch tokens get their grid position shifted by +1 when special (camera / register) tokens lead the
    sequence; the special tokens get (0, 0).
    """
    rows = torch.arange(height, device=device)
    cols = torch.arange(width, device=device)
    grid = torch.cartesian_prod(rows, cols)
    if num_special > 0:
        grid = torch.cat([grid.new_zeros(num_special, 2), grid + 1], dim=0)
    return grid.unsqueeze(0).expand(batch, -1, -1)


def rotate_half(x: torch.Tensor) -> torch.Tensor:
    """``[..., d] -> [..., d]``: ``[x1, x2] -> [-x2, x1]``."""
    first, second = x.chunk(2, dim=-1)
    return torch.cat((-second, first), dim=-1)


class RotaryEmbedding2D(nn.Module):
    """Applies 2D RoPE to queries / keys ``[N, heads, T, head_dim]`` at positions ``[N, T, 2]``.

    :meth:`tables` computes the cos / sin factors once per forward; the blocks then call :meth:`apply`.
    """

    def __init__(self, frequency: float = 100.0) -> None:
        super().__init__()
        self.frequency = float(frequency)

    def tables(self, positions: torch.Tensor, max_position: int, head_dim: int,
               dtype: torch.dtype) -> Tuple[torch.Tensor, ...]:
        """``(cos_row, sin_row, cos_col, sin_col)``, each ``[N, 1, T, head_dim / 2]``, for ``positions [N, T, 2]``
        with values up to ``max_position`` (given, so that no device sync is needed to find it)."""
        half = head_dim // 2
        exponents = torch.arange(0, half, 2, device=positions.device).float() / half
        inv_freq = 1.0 / (self.frequency ** exponents)
        steps = torch.arange(max_position + 1, device=positions.device, dtype=inv_freq.dtype)
        angles = torch.outer(steps, inv_freq).to(dtype)
        angles = torch.cat((angles, angles), dim=-1)
        cos, sin = angles.cos(), angles.sin()
        rows, cols = positions[..., 0], positions[..., 1]
        return (cos[rows][:, None], sin[rows][:, None], cos[cols][:, None], sin[cols][:, None])

    @staticmethod
    def apply(x: torch.Tensor, tables: Tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Rotate ``x [N, heads, T, head_dim]`` with :meth:`tables` of the same ``N`` and ``T``."""
        cos_row, sin_row, cos_col, sin_col = (table.to(x.dtype) for table in tables)
        rows, cols = x.chunk(2, dim=-1)
        rows = rows * cos_row + rotate_half(rows) * sin_row
        cols = cols * cos_col + rotate_half(cols) * sin_col
        return torch.cat((rows, cols), dim=-1)

    def extra_repr(self) -> str:
        return f"frequency={self.frequency:g}"
