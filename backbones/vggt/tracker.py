"""The iterative point tracker of the VGGT track head (CoTracker / VGGSfM style), official key names
``track_head.tracker.*``.

Per iteration: correlations of the track features with a feature pyramid around the current coordinates, a
flow embedding, a transformer over time and (through virtual tracks) over points, and an update of coordinates
and track features. Quirks copied from upstream because the checkpoint and its outputs depend on them: the
parameter is spelled ``updateformer.virual_tracks``; the attention blocks add their residual to the
*normalised* input; the flow embedding uses linearly spaced frequencies ``(0, 2, 4, ...) * 1000 / C``;
correlation sampling pads with zeros, feature sampling with the border value (both align_corners=True); frame
0's coordinates are reset to the query points after every iteration.
"""

from __future__ import annotations

import math
from typing import List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from .attention import Mlp

__all__ = ["BaseTrackerPredictor", "EfficientUpdateFormer", "sample_points", "sample_features",
           "flow_embedding", "grid_sincos_embedding"]


def sample_points(values: torch.Tensor, coords: torch.Tensor, padding_mode: str = "border") -> torch.Tensor:
    """Bilinear samples of ``values [N, C, H, W]`` at pixel ``coords [N, h, w, 2]`` (x, y; 0 = first pixel
    centre, align_corners=True) -> ``[N, C, h, w]``."""
    height, width = values.shape[-2:]
    scale = torch.tensor([2 / max(width - 1, 1), 2 / max(height - 1, 1)], device=coords.device, dtype=values.dtype)
    grid = coords.detach().to(values.device, values.dtype) * scale - 1
    return F.grid_sample(values, grid, align_corners=True, padding_mode=padding_mode)


def sample_features(values: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Features of ``values [B, C, H, W]`` at ``coords [B, R, 2]`` (border padding) -> ``[B, R, C]``."""
    sampled = sample_points(values, coords.unsqueeze(2))
    return sampled.permute(0, 2, 1, 3).reshape(values.shape[0], -1, sampled.shape[1] * sampled.shape[3])


def _sincos_1d(dim: int, positions: torch.Tensor) -> torch.Tensor:
    omega = torch.arange(dim // 2, dtype=torch.float64) / (dim / 2.0)
    omega = 1.0 / 10000 ** omega
    angles = torch.outer(positions.reshape(-1).double(), omega)
    return torch.cat([angles.sin(), angles.cos()], dim=1).float()


def grid_sincos_embedding(dim: int, height: int, width: int) -> torch.Tensor:
    """``[1, dim, height, width]`` fixed 2D sin-cos embedding (base 10000) of the feature grid; the first half
    of the channels encodes the column (x), the second the row (y), as upstream."""
    xs, ys = torch.meshgrid(torch.arange(width, dtype=torch.float), torch.arange(height, dtype=torch.float),
                            indexing="xy")
    embedding = torch.cat([_sincos_1d(dim // 2, xs), _sincos_1d(dim // 2, ys)], dim=1)
    return embedding.reshape(1, height, width, dim).permute(0, 3, 1, 2)


def flow_embedding(flows: torch.Tensor, channels: int) -> torch.Tensor:
    """``[N, T, 2] -> [N, T, 2 * channels]``: interleaved sin / cos of x then y at frequencies
    ``(0, 2, 4, ...) * 1000 / channels``."""
    frequencies = torch.arange(0, channels, 2, device=flows.device, dtype=torch.float32) * (1000.0 / channels)
    parts = []
    for axis in range(2):
        angles = flows[..., axis:axis + 1] * frequencies
        parts.append(torch.stack([angles.sin(), angles.cos()], dim=-1).flatten(-2))
    return torch.cat(parts, dim=-1)


class AttnBlock(nn.Module):
    """Self-attention block ``x = norm1(x); x = x + attn(x); x + mlp(norm2(x))`` (residual on the normalised x)."""

    def __init__(self, hidden_size: int, num_heads: int, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_size)
        self.norm2 = nn.LayerNorm(hidden_size)
        self.attn = nn.MultiheadAttention(embed_dim=hidden_size, num_heads=num_heads, batch_first=True)
        self.mlp = Mlp(hidden_size, int(hidden_size * mlp_ratio))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.norm1(x)
        x = x + self.attn(x, x, x, need_weights=False)[0]
        return x + self.mlp(self.norm2(x))


class CrossAttnBlock(nn.Module):
    """Cross-attention block ``x = norm1(x); x = x + attn(x, norm_context(c)); x + mlp(norm2(x))``."""

    def __init__(self, hidden_size: int, num_heads: int, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_size)
        self.norm_context = nn.LayerNorm(hidden_size)
        self.norm2 = nn.LayerNorm(hidden_size)
        self.cross_attn = nn.MultiheadAttention(embed_dim=hidden_size, num_heads=num_heads, batch_first=True)
        self.mlp = Mlp(hidden_size, int(hidden_size * mlp_ratio))

    def forward(self, x: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        x = self.norm1(x)
        context = self.norm_context(context)
        x = x + self.cross_attn(x, context, context, need_weights=False)[0]
        return x + self.mlp(self.norm2(x))


class EfficientUpdateFormer(nn.Module):
    """Transformer over ``[B, N, T, input_dim]`` track tokens -> ``[B, N, T, output_dim]`` updates."""

    def __init__(self, depth: int, input_dim: int, hidden_size: int, num_heads: int, output_dim: int,
                 mlp_ratio: float = 4.0, add_space_attn: bool = True, num_virtual_tracks: int = 64) -> None:
        super().__init__()
        self.add_space_attn = add_space_attn
        self.num_virtual_tracks = num_virtual_tracks
        self.input_norm = nn.LayerNorm(input_dim)
        self.input_transform = nn.Linear(input_dim, hidden_size, bias=True)
        self.output_norm = nn.LayerNorm(hidden_size)
        self.flow_head = nn.Linear(hidden_size, output_dim, bias=True)
        self.virual_tracks = (nn.Parameter(torch.randn(1, num_virtual_tracks, 1, hidden_size))
                              if add_space_attn else None)
        self.time_blocks = nn.ModuleList([AttnBlock(hidden_size, num_heads, mlp_ratio) for _ in range(depth)])
        if add_space_attn:
            self.space_virtual_blocks = nn.ModuleList(
                [AttnBlock(hidden_size, num_heads, mlp_ratio) for _ in range(depth)])
            self.space_point2virtual_blocks = nn.ModuleList(
                [CrossAttnBlock(hidden_size, num_heads, mlp_ratio) for _ in range(depth)])
            self.space_virtual2point_blocks = nn.ModuleList(
                [CrossAttnBlock(hidden_size, num_heads, mlp_ratio) for _ in range(depth)])
        for module in self.modules():
            if isinstance(module, nn.Linear):
                nn.init.xavier_uniform_(module.weight)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
        nn.init.trunc_normal_(self.flow_head.weight, std=0.001)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        tokens = self.input_transform(self.input_norm(tokens))
        initial = tokens
        batch, points, frames, _ = tokens.shape
        if self.add_space_attn:
            tokens = torch.cat([tokens, self.virual_tracks.repeat(batch, 1, frames, 1)], dim=1)
        total = tokens.shape[1]
        for i, time_block in enumerate(self.time_blocks):
            tokens = time_block(tokens.reshape(batch * total, frames, -1)).view(batch, total, frames, -1)
            if self.add_space_attn:
                space = tokens.permute(0, 2, 1, 3).reshape(batch * frames, total, -1)
                point_tokens, virtual_tokens = space[:, :points], space[:, points:]
                virtual_tokens = self.space_virtual2point_blocks[i](virtual_tokens, point_tokens)
                virtual_tokens = self.space_virtual_blocks[i](virtual_tokens)
                point_tokens = self.space_point2virtual_blocks[i](point_tokens, virtual_tokens)
                space = torch.cat([point_tokens, virtual_tokens], dim=1)
                tokens = space.view(batch, frames, total, -1).permute(0, 2, 1, 3)
        tokens = tokens[:, :points] + initial
        return self.flow_head(self.output_norm(tokens))


class CorrelationPyramid:
    """Feature maps ``[B, S, C, H, W]`` average-pooled into ``levels`` levels, sampled around coordinates."""

    def __init__(self, fmaps: torch.Tensor, levels: int, radius: int) -> None:
        self.radius = radius
        self.pyramid = [fmaps]
        for _ in range(levels - 1):
            batch, frames, channels, height, width = fmaps.shape
            fmaps = F.avg_pool2d(fmaps.reshape(batch * frames, channels, height, width), kernel_size=2, stride=2)
            fmaps = fmaps.reshape(batch, frames, channels, *fmaps.shape[-2:])
            self.pyramid.append(fmaps)
        steps = torch.linspace(-radius, radius, 2 * radius + 1, device=fmaps.device, dtype=fmaps.dtype)
        self.delta = torch.stack(torch.meshgrid(steps, steps, indexing="ij"), dim=-1)

    def sample(self, targets: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
        """``targets [B, S, N, C]``, ``coords [B, S, N, 2]`` -> ``[B, S, N, levels * (2r+1)^2]``."""
        batch, frames, points, channels = targets.shape
        window = 2 * self.radius + 1
        sampled = []
        for level, fmaps in enumerate(self.pyramid):
            height, width = fmaps.shape[-2:]
            corr = torch.matmul(targets, fmaps.reshape(batch, frames, channels, height * width)) / math.sqrt(channels)
            centres = coords.reshape(batch * frames * points, 1, 1, 2) / (2 ** level)
            grid = centres + self.delta.to(coords.device, coords.dtype).view(1, window, window, 2)
            values = sample_points(corr.reshape(batch * frames * points, 1, height, width), grid, padding_mode="zeros")
            sampled.append(values.view(batch, frames, points, -1))
        return torch.cat(sampled, dim=-1)


class BaseTrackerPredictor(nn.Module):
    """Tracker: ``forward(query_points [B, N, 2], fmaps [B, S, C, H', W'])`` -> (tracks per iteration
    ``[B, S, N, 2]`` in input pixels, vis ``[B, S, N]``, conf ``[B, S, N]`` or None)."""

    def __init__(self, stride: int = 1, corr_levels: int = 5, corr_radius: int = 4, latent_dim: int = 128,
                 hidden_size: int = 384, use_spaceatt: bool = True, depth: int = 6, max_scale: int = 518,
                 predict_conf: bool = True, num_heads: int = 8, num_virtual_tracks: int = 64) -> None:
        super().__init__()
        self.stride, self.latent_dim, self.max_scale = stride, latent_dim, max_scale
        self.corr_levels, self.corr_radius = corr_levels, corr_radius
        self.predict_conf = predict_conf
        self.flows_emb_dim = latent_dim // 2
        self.corr_mlp = Mlp(corr_levels * (2 * corr_radius + 1) ** 2, hidden_size, latent_dim)
        self.transformer_dim = 3 * latent_dim + 4
        self.query_ref_token = nn.Parameter(torch.randn(1, 2, self.transformer_dim))
        self.updateformer = EfficientUpdateFormer(depth, self.transformer_dim, hidden_size, num_heads,
                                                  latent_dim + 2, add_space_attn=use_spaceatt,
                                                  num_virtual_tracks=num_virtual_tracks)
        self.fmap_norm = nn.LayerNorm(latent_dim)
        self.ffeat_norm = nn.GroupNorm(1, latent_dim)
        self.ffeat_updater = nn.Sequential(nn.Linear(latent_dim, latent_dim), nn.GELU())
        self.vis_predictor = nn.Sequential(nn.Linear(latent_dim, 1))
        if predict_conf:
            self.conf_predictor = nn.Sequential(nn.Linear(latent_dim, 1))

    def forward(self, query_points: torch.Tensor, fmaps: torch.Tensor,
                iters: int = 4) -> Tuple[List[torch.Tensor], torch.Tensor, Optional[torch.Tensor]]:
        batch, points, _ = query_points.shape
        _, frames, channels, height, width = fmaps.shape
        fmaps = self.fmap_norm(fmaps.permute(0, 1, 3, 4, 2)).permute(0, 1, 4, 2, 3)
        query = query_points / float(self.stride)
        coords = query.reshape(batch, 1, points, 2).repeat(1, frames, 1, 1)
        track_feats = sample_features(fmaps[:, 0], coords[:, 0]).unsqueeze(1).repeat(1, frames, 1, 1)
        pyramid = CorrelationPyramid(fmaps, self.corr_levels, self.corr_radius)
        position = grid_sincos_embedding(self.transformer_dim, height, width).to(query_points.device)
        query_position = sample_features(position.expand(batch, -1, -1, -1), coords[:, 0])
        query_position = query_position.reshape(batch * points, 1, -1)
        ref_token = torch.cat([self.query_ref_token[:, :1], self.query_ref_token[:, 1:2].expand(-1, frames - 1, -1)],
                              dim=1)
        tracks = []
        for _ in range(iters):
            coords = coords.detach()  # no backpropagation through the iterations, as upstream
            corr = self.corr_mlp(pyramid.sample(track_feats, coords).permute(0, 2, 1, 3).reshape(batch * points,
                                                                                               frames, -1))
            flows = (coords - coords[:, :1]).permute(0, 2, 1, 3).reshape(batch * points, frames, 2)
            flows_emb = torch.cat([flow_embedding(flows, self.flows_emb_dim), flows / self.max_scale,
                                   flows / self.max_scale], dim=-1)
            feats = track_feats.permute(0, 2, 1, 3).reshape(batch * points, frames, self.latent_dim)
            x = torch.cat([flows_emb, corr, feats], dim=2) + query_position
            x = x + ref_token.to(x.device, x.dtype)
            delta = self.updateformer(x.reshape(batch, points, frames, -1)).reshape(batch * points, frames, -1)
            delta_feats = delta[:, :, 2:].reshape(-1, self.latent_dim)
            feats = self.ffeat_updater(self.ffeat_norm(delta_feats)) + feats.reshape(-1, self.latent_dim)
            track_feats = feats.reshape(batch, points, frames, self.latent_dim).permute(0, 2, 1, 3)
            coords = coords + delta[:, :, :2].reshape(batch, points, frames, 2).permute(0, 2, 1, 3)
            coords = torch.cat([query.unsqueeze(1), coords[:, 1:]], dim=1)  # frame 0 stays at the query points
            tracks.append(coords * self.stride)
        flat = track_feats.reshape(batch * frames * points, self.latent_dim)
        vis = torch.sigmoid(self.vis_predictor(flat).reshape(batch, frames, points))
        conf = torch.sigmoid(self.conf_predictor(flat).reshape(batch, frames, points)) if self.predict_conf else None
        return tracks, vis, conf
