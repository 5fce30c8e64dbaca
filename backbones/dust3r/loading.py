"""Reading DUSt3R-family checkpoints safely and fitting them to a model.

Accepted sources (nothing is ever downloaded, nothing is ``eval``-ed, no pickle may run code):

- official ``.pth`` files ``{'model': state_dict, 'args': Namespace(model="AsymmetricCroCo3DStereo(...)")}``,
  read with ``torch.load(weights_only=True)`` allowing only ``argparse.Namespace``; ``args.model`` goes through
  the literal parser :func:`~.config.parse_constructor_string`;
- bare state dicts (``.pth`` / ``.safetensors``); their architecture is inferred from the tensor shapes;
- Hugging Face style folders (``config.json`` + ``model.safetensors``) and ``org/name`` ids in the local cache.

The DPT convolutions ``scratch.layer{1..4}_rn`` are also stored as ``scratch.layer_rn.{0..3}`` by ``torch.save``
and only under the first name by ``safetensors.save_model``; either is accepted.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Type

import torch

from geoadapt.weights import CheckpointError, load_strict, read_checkpoint

from .config import ARCHITECTURE_FIELDS, ConfigError, Dust3rConfig, parse_constructor_string

__all__ = ["Dust3rCheckpoint", "read_dust3r_checkpoint", "infer_config", "complete_state_dict", "build_loaded"]

# Fields that the tensor shapes determine (heads and RoPE base cannot be read off shapes).
SHAPE_FIELDS = ("patch_size", "enc_embed_dim", "enc_depth", "dec_embed_dim", "dec_depth", "mlp_ratio",
                "norm_im2_in_dec", "head_type")
DEFAULT_HEAD_DIM = 64  # the official models' head size, used to guess head counts of a bare state dict


@dataclass
class Dust3rCheckpoint:
    """A checkpoint's weights and, when the file says it, its architecture.

    Attributes:
        state_dict: key -> tensor, official names.
        config: from ``args.model`` or ``config.json``; None for a bare state dict.
        path: the file the weights came from.
    """

    state_dict: Dict[str, torch.Tensor]
    config: Optional[Dust3rConfig]
    path: Path


def read_dust3r_checkpoint(source, config_class: Type[Dust3rConfig] = Dust3rConfig) -> Dust3rCheckpoint:
    """Read ``source`` (file, folder or cached ``org/name``) without running code; see the module docstring.

    ``config_class`` parses the architecture the file describes (MASt3R's for ``AsymmetricMASt3R(...)``).

    Raises:
        CheckpointError: unreadable or unsafe file, or an architecture description that does not parse.
    """
    content, config_json, path = read_checkpoint(source, safe_globals=[argparse.Namespace])
    config = None
    if isinstance(content, Mapping) and "model" in content and isinstance(content["model"], Mapping):
        args = content.get("args")
        model_string = args.get("model") if isinstance(args, Mapping) else getattr(args, "model", None)
        state_dict = dict(content["model"])
        if model_string is not None:
            config = _config_or_error(lambda: config_class.from_kwargs(
                parse_constructor_string(model_string, f"{path}: args.model", config_class), f"{path}: args.model"))
    elif isinstance(content, Mapping):
        state_dict = dict(content)
    else:
        raise CheckpointError(f"{path} holds a {type(content).__name__}, not a state dict or an official "
                              "{'model': ..., 'args': ...} checkpoint")
    bad = [key for key, value in state_dict.items() if not isinstance(key, str) or not isinstance(value, torch.Tensor)]
    if bad:
        raise CheckpointError(f"{path}: the state dict holds entries that are not str -> tensor: {bad[:5]}")
    if config_json is not None:
        source_name = f"{path.parent / 'config.json'}"
        config = _config_or_error(lambda: config_class.from_kwargs(config_json, source_name))
    return Dust3rCheckpoint(state_dict, config, path)


def _config_or_error(build) -> Dust3rConfig:
    try:
        return build()
    except (ConfigError, TypeError) as error:
        raise CheckpointError(str(error)) from None


def _count_blocks(state_dict: Mapping[str, torch.Tensor], prefix: str) -> int:
    pattern = re.compile(rf"{re.escape(prefix)}\.(\d+)\.")
    indices = {int(m.group(1)) for key in state_dict if (m := pattern.match(key))}
    return max(indices) + 1 if indices else 0


def infer_config(state_dict: Mapping[str, torch.Tensor], source: str = "state dict",
                 config_class: Type[Dust3rConfig] = Dust3rConfig, **known: Any) -> Dust3rConfig:
    """The architecture a bare ``state_dict`` implies: shapes give dims and depths; ``known`` gives the rest.

    Head counts not given in ``known`` assume the official head size of 64.

    Raises:
        CheckpointError: the keys are not a DUSt3R state dict, or a head count cannot be guessed.
    """
    for key in ("patch_embed.proj.weight", "decoder_embed.weight", "enc_blocks.0.mlp.fc1.weight"):
        if key not in state_dict:
            raise CheckpointError(f"{source} is not a DUSt3R state dict: it has no {key!r} "
                                  f"(first keys: {list(state_dict)[:5]})")
    enc_dim, _, patch, _ = state_dict["patch_embed.proj.weight"].shape
    dec_dim = state_dict["decoder_embed.weight"].shape[0]
    values: Dict[str, Any] = dict(
        patch_size=int(patch), enc_embed_dim=int(enc_dim), dec_embed_dim=int(dec_dim),
        enc_depth=_count_blocks(state_dict, "enc_blocks"), dec_depth=_count_blocks(state_dict, "dec_blocks"),
        mlp_ratio=state_dict["enc_blocks.0.mlp.fc1.weight"].shape[0] / enc_dim,
        norm_im2_in_dec="dec_blocks.0.norm_y.weight" in state_dict,
        head_type=_head_type(state_dict))
    if values["head_type"].endswith("dpt"):
        values.update(_dpt_widths(state_dict, source))
    for prefix, dim in (("enc", enc_dim), ("dec", dec_dim)):
        name = f"{prefix}_num_heads"
        if name not in known:
            if dim % DEFAULT_HEAD_DIM:
                raise CheckpointError(f"{source} has no architecture description and {prefix}_embed_dim={dim} is "
                                      f"not a multiple of {DEFAULT_HEAD_DIM}: pass {name}=... explicitly")
            values[name] = int(dim) // DEFAULT_HEAD_DIM
    values.update(known)
    return _config_or_error(lambda: config_class.from_kwargs(values, source))


def _dpt_widths(state_dict: Mapping[str, torch.Tensor], source: str) -> Dict[str, Any]:
    """``dpt_layer_dims`` and ``dpt_feature_dim`` from the first head's DPT weights (official files: 96...768, 256)."""
    prefix = "downstream_head1.dpt."
    keys = [f"{prefix}act_postprocess.{level}.0.weight" for level in range(4)] + [
        f"{prefix}scratch.refinenet1.out_conv.weight"]
    missing = [key for key in keys if key not in state_dict]
    if missing:
        raise CheckpointError(f"{source} has DPT weights but not {missing[0]!r}: not a DUSt3R DPT head")
    return dict(dpt_layer_dims=tuple(int(state_dict[key].shape[0]) for key in keys[:4]),
                dpt_feature_dim=int(state_dict[keys[4]].shape[0]))


def _head_type(state_dict: Mapping[str, torch.Tensor]) -> str:
    """The head the keys show: MASt3R's descriptor MLP beside a DPT is ``catmlp+dpt``."""
    if any(".head_local_features." in key for key in state_dict):
        return "catmlp+dpt"
    return "dpt" if any(".dpt." in key for key in state_dict) else "linear"


def complete_state_dict(state_dict: Mapping[str, torch.Tensor], config: Dust3rConfig) -> Dict[str, torch.Tensor]:
    """Add the names official files may leave out: DPT ``layer_rn`` aliases, and ``dec_blocks2`` for CroCo files.

    A CroCo pre-training checkpoint has one decoder; the official loader then starts ``dec_blocks2`` as a copy
    of ``dec_blocks``, and so does this.
    """
    state = dict(state_dict)
    if config.head_type.endswith("dpt"):
        for head in ("downstream_head1", "downstream_head2"):
            for index in range(4):
                named = f"{head}.dpt.scratch.layer{index + 1}_rn.weight"
                listed = f"{head}.dpt.scratch.layer_rn.{index}.weight"
                if named in state and listed not in state:
                    state[listed] = state[named]
                elif listed in state and named not in state:
                    state[named] = state[listed]
    if not any(key.startswith("dec_blocks2.") for key in state):
        for key in [k for k in state if k.startswith("dec_blocks.")]:
            state["dec_blocks2." + key[len("dec_blocks."):]] = state[key]
    return state


def build_loaded(config: Dust3rConfig, checkpoint: Dust3rCheckpoint, hint: str = "", model_class=None):
    """A ``model_class`` (default :class:`~.model.Dust3rBackbone`) of ``config`` holding ``checkpoint``'s weights
    (as float32).

    The model is built on the meta device and takes the checkpoint's tensors, so no random initialisation is
    computed and no second copy of the weights is allocated. A misfit lists the first missing / unexpected
    keys and ``hint``.
    """
    from .model import Dust3rBackbone

    state = complete_state_dict(checkpoint.state_dict, config)
    state = {key: value.float() if value.is_floating_point() else value for key, value in state.items()}
    with torch.device("meta"):
        model = (model_class or Dust3rBackbone)(config)
    load_strict(model, state, source=str(checkpoint.path), hint=hint, assign=True)  # keeps requires_grad
    return model


def architecture_differences(expected: Dust3rConfig, found: Dust3rConfig, names=ARCHITECTURE_FIELDS) -> Dict[str, Any]:
    """``{field: (expected, found)}`` for the ``names`` where the two configs differ."""
    return {name: (getattr(expected, name), getattr(found, name))
            for name in names if getattr(expected, name) != getattr(found, name)}
