"""Loading official VGGT weights (``model.safetensors``, ``model.pt``, Hugging Face folders), strictly, from local
files only.

The official files are plain state dicts with the ``VGGT()`` key names (no prefix). Two common wrappings are
unwrapped explicitly: a training checkpoint ``{"model": state_dict, ...}`` and a ``module.`` prefix from
DistributedDataParallel. Anything else that does not fit is an error listing missing / unexpected keys.
The non-persistent ``aggregator._resnet_mean`` / ``_resnet_std`` buffers are built by the module itself.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Tuple

import torch

from geoadapt.weights import CheckpointError, load_strict, read_checkpoint

__all__ = ["read_vggt_checkpoint", "load_vggt_weights", "unwrap_state_dict"]


def unwrap_state_dict(content: Any, source: str, what: str = "a VGGT state dict") -> Dict[str, torch.Tensor]:
    """The state dict inside ``content`` (a state dict, or ``{"model": state_dict}``), without a ``module.`` prefix."""
    if isinstance(content, Mapping) and "model" in content and isinstance(content["model"], Mapping):
        content = content["model"]
    if not isinstance(content, Mapping) or not all(isinstance(v, torch.Tensor) for v in content.values()):
        raise CheckpointError(f"{source} does not hold {what} (a mapping of parameter names to tensors)")
    if content and all(key.startswith("module.") for key in content):
        content = {key[len("module."):]: value for key, value in content.items()}
    return dict(content)


def read_vggt_checkpoint(source: str) -> Tuple[Dict[str, torch.Tensor], Optional[Dict[str, Any]]]:
    """``(state_dict, config.json or None)`` of a VGGT weights file or folder."""
    content, config, path = read_checkpoint(source)
    return unwrap_state_dict(content, str(path)), config


def load_vggt_weights(model: torch.nn.Module, state_dict: Mapping[str, torch.Tensor], source: str,
                      assign: bool = False) -> None:
    """Load ``state_dict`` into ``model`` strictly (raises :class:`~geoadapt.weights.CheckpointError` listing the
    keys that do not fit). ``assign=True`` is for a model built on the meta device: the checkpoint's tensors, cast
    to float32, become its parameters, and the normalisation buffers are then built on their device."""
    if assign:
        state_dict = {key: value.float() if value.is_floating_point() else value for key, value in state_dict.items()}
    load_strict(model, state_dict, source=source, assign=assign,
                hint="is the architecture right? pass the checkpoint's config (or a folder with its config.json) "
                     "to create_backbone('vggt', ...)")
    if assign:
        model.aggregator.build_normalisation(next(model.parameters()).device)
