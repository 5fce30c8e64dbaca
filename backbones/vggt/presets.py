"""Registered VGGT backbones: the family ``vggt`` (any nested config), ``vggt_1b`` and the tiny ``vggt_tiny``.

Every factory is ``fn(pretrained=None, **config) -> VGGTBackbone``. ``config`` is the nested architecture
description (partial dicts merge into the preset's), plus the run options of
:data:`~geoadapt.backbones.vggt.model.MODEL_OPTIONS`. With ``pretrained`` a Hugging Face style folder, its
``config.json`` (when present) is merged first, then ``config``; the weights load strictly.
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Mapping, Optional

import torch

from geoadapt.registry import BACKBONES
from geoadapt.weights import read_config_json, resolve_pretrained

from .config import merge_partial
from .loading import load_vggt_weights, read_vggt_checkpoint
from .model import MODEL_OPTIONS, VGGTBackbone

__all__ = ["VGGT_TINY_CONFIG", "build_vggt"]

VGGT_TINY_CONFIG: Dict[str, Any] = {
    "img_size": 56,
    "patch_size": 14,
    "embed_dim": 64,
    "patch_embed": {"embed_dim": 64, "depth": 2, "num_heads": 4, "mlp_ratio": 4, "num_register_tokens": 2},
    "aggregator": {"depth": 5, "num_heads": 4, "mlp_ratio": 4.0, "num_register_tokens": 2,
                   "cached_layer_indices": [0, 2, 3, 4]},
    "camera_head": {"dim_in": 128, "trunk_depth": 2, "num_heads": 4},
    "depth_head": {"dim_in": 128, "features": 16, "out_channels": [8, 16, 24, 32],
                   "intermediate_layer_idx": [0, 2, 3, 4]},
    "point_head": {"dim_in": 128, "features": 16, "out_channels": [8, 16, 24, 32],
                   "intermediate_layer_idx": [0, 2, 3, 4]},
    "track_head": {"dim_in": 128, "features": 16, "corr_levels": 3, "corr_radius": 2, "hidden_size": 32,
                   "tracker_depth": 2, "tracker_num_heads": 8, "num_virtual_tracks": 64,
                   "feature_extractor": {"features": 16, "out_channels": [8, 16, 24, 32],
                                         "intermediate_layer_idx": [0, 2, 3, 4]}},
}
"""The architecture of the golden case ``golden_vggt_tiny`` (1.4 M parameters), for tests."""


def build_vggt(base: Mapping[str, Any], pretrained: Optional[str] = None, **config: Any) -> VGGTBackbone:
    """Build a :class:`VGGTBackbone` from ``base`` updated by ``pretrained``'s ``config.json`` and ``config``."""
    options = {key: config.pop(key) for key in MODEL_OPTIONS if key in config}
    architecture = copy.deepcopy(dict(base))
    state_dict = None
    if pretrained is not None:
        location = resolve_pretrained(pretrained)
        if location.is_dir():
            architecture = merge_partial(architecture, read_config_json(location) or {})
        state_dict, _ = read_vggt_checkpoint(str(location))
    if state_dict is None:
        return VGGTBackbone(merge_partial(architecture, config), **options)
    # Built on the meta device and given the checkpoint's tensors: no random init, no second copy of the weights.
    with torch.device("meta"):
        model = VGGTBackbone(merge_partial(architecture, config), **options)
    load_vggt_weights(model, state_dict, str(pretrained), assign=True)
    return model


@BACKBONES.register("vggt")
def vggt(pretrained: Optional[str] = None, **config: Any) -> VGGTBackbone:
    """The VGGT family: any nested architecture description (VGGT-1B values for what is left out)."""
    return build_vggt({}, pretrained, **config)


@BACKBONES.register("vggt_1b")
def vggt_1b(pretrained: Optional[str] = None, **config: Any) -> VGGTBackbone:
    """VGGT-1B (``facebook/VGGT-1B``: 1.26 B parameters, 518 px, all four heads)."""
    return build_vggt({}, pretrained, **config)


@BACKBONES.register("vggt_tiny")
def vggt_tiny(pretrained: Optional[str] = None, **config: Any) -> VGGTBackbone:
    """The golden-case architecture (``embed_dim`` 64, 5 layers, all heads; 1.4 M parameters), for tests."""
    return build_vggt(VGGT_TINY_CONFIG, pretrained, **config)
