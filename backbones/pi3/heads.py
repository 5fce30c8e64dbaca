"""π³'s three output branches, with the official names: ``TransformerDecoder`` (``projects``, ``blocks``,
``linear_out``), ``LinearPts3d`` (``proj``) and ``CameraHead`` (``res_conv``, ``more_mlps``, ``fc_t``, ``fc_rot``).

Every branch reads the decoder's last two blocks concatenated on channels, ``[B*N, R + h*w, 2C]`` (R register
tokens first); the registers are dropped only before :class:`LinearPts3d` and :class:`CameraHead`.
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from ..vggt.attention import Block

__all__ = ["TransformerDecoder", "LinearPts3d", "CameraHead", "rotation_from_9d", "LAYER_NORM_EPS"]

LAYER_NORM_EPS = 1e-6


class TransformerDecoder(nn.Module):
    """``projects`` Linear(in -> D), ``depth`` RoPE blocks (no LayerScale, no qk-norm), ``linear_out`` (no norm)."""

    def __init__(self, in_dim: int, dec_embed_dim: int, depth: int, num_heads: int, mlp_ratio: float,
                 out_dim: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.projects = nn.Linear(in_dim, dec_embed_dim)
        self.blocks = nn.ModuleList([Block(dec_embed_dim, num_heads, mlp_ratio, rope=True, norm_eps=LAYER_NORM_EPS)
                                     for _ in range(depth)])
        self.linear_out = nn.Linear(dec_embed_dim, out_dim)
        self.gradient_checkpointing = False

    @property
    def head_dim(self) -> int:
        return self.projects.out_features // self.num_heads

    def forward(self, hidden: torch.Tensor, rope_tables: Tuple[torch.Tensor, ...]) -> torch.Tensor:
        """``hidden [B*N, T, in]`` -> ``[B*N, T, out]``, every view attending within itself."""
        hidden = self.projects(hidden)
        for block in self.blocks:
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                hidden = torch.utils.checkpoint.checkpoint(block, hidden, rope_tables, use_reentrant=False)
            else:
                hidden = block(hidden, rope_tables)
        return self.linear_out(hidden)


class LinearPts3d(nn.Module):
    """``proj`` Linear(D -> c * p * p) per patch token, then a pixel shuffle: ``[B*N, h*w, D] -> [B*N, H, W, c]``."""

    def __init__(self, patch_size: int, dim: int, output_dim: int) -> None:
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Linear(dim, output_dim * patch_size ** 2)

    def forward(self, tokens: torch.Tensor, grid: Tuple[int, int]) -> torch.Tensor:
        features = self.proj(tokens).transpose(-1, -2).unflatten(-1, grid)
        return F.pixel_shuffle(features, self.patch_size).permute(0, 2, 3, 1)


class ResConvBlock(nn.Module):
    """``x + relu(res_conv3(relu(res_conv2(relu(res_conv1(x))))))`` (linear layers despite the name)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.res_conv1 = nn.Linear(dim, dim)
        self.res_conv2 = nn.Linear(dim, dim)
        self.res_conv3 = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + F.relu(self.res_conv3(F.relu(self.res_conv2(F.relu(self.res_conv1(x))))))


def rotation_from_9d(raw: torch.Tensor) -> torch.Tensor:
    """``[..., 9]`` -> ``[..., 3, 3]``: the rotation closest to the row-normalised, row-major 3x3 matrix.

    With ``M = U S V^T``: ``R = U diag(1, 1, det(U V^T)) V^T`` (independent of the SVD's sign choices).
    """
    matrix = F.normalize(raw.unflatten(-1, (3, 3)), p=2, dim=-1)
    u, _, vh = torch.linalg.svd(matrix)
    det = torch.linalg.det(u @ vh)
    u = torch.cat((u[..., :2], u[..., 2:] * det[..., None, None]), dim=-1)
    return u @ vh


class CameraHead(nn.Module):
    """Patch tokens ``[B*N, h*w, D]`` -> camera-to-world poses ``[B*N, 4, 4]`` in the model's own world frame."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.res_conv = nn.ModuleList([ResConvBlock(dim) for _ in range(2)])
        self.more_mlps = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, dim), nn.ReLU())
        self.fc_t = nn.Linear(dim, 3)
        self.fc_rot = nn.Linear(dim, 9)

    def forward(self, tokens: torch.Tensor, intermediates: Optional[dict] = None) -> torch.Tensor:
        for block in self.res_conv:
            tokens = block(tokens)
        features = self.more_mlps(tokens.mean(dim=1))  # the official average pool over the h x w map
        translation, raw_rotation = self.fc_t(features), self.fc_rot(features)
        if intermediates is not None:
            intermediates.update({"camera_head.fc_t": translation, "camera_head.fc_rot": raw_rotation})
        pose = torch.zeros(*translation.shape[:-1], 4, 4, dtype=translation.dtype, device=translation.device)
        pose[..., :3, :3] = rotation_from_9d(raw_rotation)
        pose[..., :3, 3] = translation
        pose[..., 3, 3] = 1.0
        return pose
