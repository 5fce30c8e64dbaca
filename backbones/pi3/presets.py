"""Registered π³ backbones: ``pi3`` (the official size, or any nested config) and the tiny ``pi3_tiny``.

``create_backbone("pi3", pretrained=FOLDER_OR_FILE, **config)``: ``pretrained`` is the official Hugging Face
folder (``config.json`` with the constructor arguments + ``model.safetensors``), a bare ``.safetensors`` /
``.pth`` state dict, or an ``org/name`` id in the local cache. Weights load strictly, without running pickle
code; a file without the ``image_mean`` / ``image_std`` buffers gets the official ImageNet constants.
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Mapping, Optional

import torch

from geoadapt.registry import BACKBONES
from geoadapt.weights import CheckpointError, load_strict, read_checkpoint

from ..vggt.aggregator import IMAGENET_MEAN, IMAGENET_STD
from ..vggt.config import merge_partial
from ..vggt.loading import unwrap_state_dict
from .config import from_constructor_kwargs
from .model import Pi3Backbone

__all__ = ["PI3_TINY_CONFIG", "build_pi3", "read_pi3_checkpoint"]

PI3_TINY_CONFIG: Dict[str, Any] = {
    "encoder": {"img_size": 56, "embed_dim": 64, "depth": 2, "num_heads": 4},
    "decoder": {"embed_dim": 64, "depth": 4, "num_heads": 4},
    "point_decoder": {"dec_embed_dim": 48, "depth": 2, "num_heads": 4, "out_dim": 32},
    "camera_decoder": {"dec_embed_dim": 48, "depth": 2, "num_heads": 4, "out_dim": 32},
}
"""The architecture of the golden case ``golden_pi3_tiny`` (568 k parameters), for tests."""

_BUFFERS = {"image_mean": IMAGENET_MEAN, "image_std": IMAGENET_STD}


def read_pi3_checkpoint(source: str) -> tuple:
    """``(state_dict, partial config from config.json or {}, path)`` of a π³ weights file or folder."""
    content, config_json, path = read_checkpoint(source)
    state_dict = unwrap_state_dict(content, str(path), "a π³ state dict")
    partial = from_constructor_kwargs(config_json, f"{path.parent / 'config.json'}") if config_json else {}
    return state_dict, partial, path


def _load(model: Pi3Backbone, state_dict: Mapping[str, torch.Tensor], source: str) -> None:
    state = {key: value.float() if value.is_floating_point() else value for key, value in state_dict.items()}
    for name, values in _BUFFERS.items():  # persistent buffers of fixed values: accept files that leave them out
        state.setdefault(name, torch.tensor(values).view(1, 3, 1, 1))
    load_strict(model, state, source=source, assign=True,
                hint="is the architecture right? pass the checkpoint's config to create_backbone('pi3', ...)")


def build_pi3(base: Mapping[str, Any], pretrained: Optional[str] = None, **config: Any) -> Pi3Backbone:
    """A :class:`Pi3Backbone` of ``base`` updated by ``pretrained``'s ``config.json`` and then ``config``."""
    architecture = copy.deepcopy(dict(base))
    if pretrained is None:
        return Pi3Backbone(merge_partial(architecture, config))
    state_dict, partial, path = read_pi3_checkpoint(pretrained)
    architecture = merge_partial(merge_partial(architecture, partial), config)
    # Built on the meta device and given the checkpoint's tensors: no random init, no second copy of the weights.
    with torch.device("meta"):
        model = Pi3Backbone(architecture)
    _load(model, state_dict, str(path))
    return model


@BACKBONES.register("pi3")
def pi3(pretrained: Optional[str] = None, **config: Any) -> Pi3Backbone:
    """π³ (``yyfz233/Pi3``: 959 M parameters); ``config`` overrides any part of the nested description."""
    return build_pi3({}, pretrained, **config)


@BACKBONES.register("pi3_tiny")
def pi3_tiny(pretrained: Optional[str] = None, **config: Any) -> Pi3Backbone:
    """The golden-case architecture (width 64, 4 decoder blocks; 568 k parameters), for tests."""
    return build_pi3(PI3_TINY_CONFIG, pretrained, **config)
