"""The VGGT track head: a feature-only DPT head (``feature_extractor``, half resolution, no UV embedding)
feeding the iterative :class:`~geoadapt.backbones.vggt.tracker.BaseTrackerPredictor` (``tracker``)."""

from __future__ import annotations

from typing import List, Optional, Tuple

import torch
from torch import nn

from .config import TrackHeadConfig
from .dpt_head import DPTHead
from .tracker import BaseTrackerPredictor

__all__ = ["TrackHead"]


class TrackHead(nn.Module):
    """``forward(layers, images, patch_start_idx, query_points [B, N, 2])`` -> (tracks per iteration
    ``[B, S, N, 2]``, vis ``[B, S, N]``, conf ``[B, S, N]``); ``track_feature_maps`` holds the last features."""

    def __init__(self, config: TrackHeadConfig, patch_size: int) -> None:
        super().__init__()
        self.feature_extractor = DPTHead.from_config(config.feature_extractor, config.dim_in, patch_size)
        self.tracker = BaseTrackerPredictor(
            stride=config.stride, corr_levels=config.corr_levels, corr_radius=config.corr_radius,
            latent_dim=config.features, hidden_size=config.hidden_size, use_spaceatt=config.use_spaceatt,
            depth=config.tracker_depth, max_scale=config.max_scale, predict_conf=config.predict_conf,
            num_heads=config.tracker_num_heads, num_virtual_tracks=config.num_virtual_tracks)
        self.iters = config.iters

    def forward(self, layers: List[torch.Tensor], images: torch.Tensor, patch_start_idx: int,
                query_points: torch.Tensor, iters: Optional[int] = None, frames_chunk_size: Optional[int] = 8
                ) -> Tuple[List[torch.Tensor], torch.Tensor, Optional[torch.Tensor], torch.Tensor]:
        feature_maps = self.feature_extractor(layers, images, patch_start_idx, frames_chunk_size)
        tracks, vis, conf = self.tracker(query_points, feature_maps, iters=iters or self.iters)
        return tracks, vis, conf, feature_maps
