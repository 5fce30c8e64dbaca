"""Adapter files: saving, loading and merging the adapters attached to a model, whatever they are.

Everything here reads the ``ADAPTERS`` records (:mod:`geoadapt.adapters`) and the model's state object
(:func:`geoadapt.model_state.model_state`); no adapter is named. An adapter file is a safetensors file of only the
adapters' tensors (their model state-dict keys, unchanged), with a JSON record in the safetensors metadata under
the key ``"geoadapt"``::

    {"format": 1,
     "backbone": {"family": "dust3r", "preset": "dust3r_vitl_224_linear", "config": {...}},
     "adapters": [{"kind": "lora", "config": {...}}, {"kind": "drm", "config": {...}}]}
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple, Union

import torch

from geoadapt.adapters import (adapter_spec, adapter_state_dict, attached_specs, base_state_dict, check_backbone,
                               install_adapter, mark_only_adapters_trainable)
from geoadapt.backbone_base import GeometryBackbone
from geoadapt.files import atomic_target
from geoadapt.model_state import model_state
from geoadapt.weights import CheckpointError

__all__ = [
    "adapter_state_dict",
    "base_state_dict",
    "mark_only_adapters_trainable",
    "check_backbone",
    "adapters_record",
    "reattach",
    "save_adapters",
    "load_adapters",
    "load_adapter_weights",
    "merge_adapters",
]

logger = logging.getLogger(__name__)

PathLike = Union[str, os.PathLike]

FORMAT_VERSION = 1
METADATA_KEY = "geoadapt"


def _jsonable(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples become lists), so records compare equal after a round trip."""
    return json.loads(json.dumps(value, default=str))


def backbone_identity(model: GeometryBackbone) -> Dict[str, Any]:
    """The backbone's family, preset and config, as files record them to refuse another backbone."""
    return {"family": model.family, "preset": model.preset, "config": _jsonable(model.config)}


def adapters_record(model: GeometryBackbone) -> Dict[str, Any]:
    """The metadata record of a file holding ``model``'s adapters (module docstring)."""
    return {"format": FORMAT_VERSION, "backbone": backbone_identity(model),
            "adapters": [{"kind": name, "config": attached.record()}
                         for name, attached in model_state(model).adapters.items()]}


def save_adapters(model: GeometryBackbone, path: PathLike, *, peft_folder: Optional[PathLike] = None) -> Path:
    """Write only the adapter weights of ``model`` (LoRA + DRM) to the safetensors file ``path``.

    The file's metadata holds the adapter configurations and the backbone's preset and config (module docstring),
    so :func:`load_adapters` can re-attach them to a fresh model and refuse a different backbone.

    Args:
        model: the adapted backbone.
        path: the adapter file.
        peft_folder: also write LoRA as peft itself saves it (``adapter_config.json`` +
            ``adapter_model.safetensors``), for ``peft.PeftModel.from_pretrained(base_model, peft_folder)``;
            a feature injector (the DRM) has no peft form and is only in ``path``.

    Returns:
        the path written.

    Raises:
        ValueError: no adapter is attached, or LoRA was merged into the base weights (an adapter file cannot hold
            merged weights: save before :func:`merge_adapters`).
    """
    check_backbone(model, "save_adapters")
    state = model_state(model)
    if state.merged:
        raise ValueError(f"{', '.join(state.merged)} was merged into the base weights of this model, so an adapter "
                         "file cannot restore it; call save_adapters before merge_adapters (or save the full "
                         "state_dict)")
    if not state.adapters:
        raise ValueError("save_adapters: no adapter is attached to this model (use geoadapt.attach_lora / "
                         "geoadapt.attach_drm first)")
    from safetensors.torch import save_file

    tensors = {key: value.detach().to("cpu").contiguous() for key, value in adapter_state_dict(model).items()}
    path = Path(path)
    with atomic_target(path) as temporary:
        save_file(tensors, str(temporary), metadata={METADATA_KEY: json.dumps(adapters_record(model))})
    logger.info("saved %d adapter tensors (%s) to %s", len(tensors), ", ".join(state.adapters), path)
    if peft_folder is not None:
        _save_peft_forms(model, Path(peft_folder))
    return path


def _save_peft_forms(model: GeometryBackbone, folder: Path) -> None:
    """Each attached adapter that has a peft form, written to ``folder`` as peft saves it."""
    writers = [spec.save_peft for spec in attached_specs(model) if spec.save_peft is not None]
    if not writers:
        raise ValueError(f"save_adapters(peft_folder=...): none of the attached adapters "
                         f"({', '.join(model_state(model).adapters) or 'none'}) has a peft form")
    for write in writers:
        write(model, folder)


def read_adapter_file(path: PathLike) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
    """``(tensors, record)`` of an adapter file written by :func:`save_adapters`.

    Raises:
        CheckpointError: the file is missing, not safetensors, or has no geoadapt record.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"adapter file {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
            tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    except Exception as error:
        raise CheckpointError(f"cannot read adapter file {path} as safetensors: {error}") from None
    if METADATA_KEY not in metadata:
        raise CheckpointError(f"{path} is not a geoadapt adapter file: its safetensors metadata has no "
                              f"{METADATA_KEY!r} record (found keys: {sorted(metadata) or 'none'})")
    try:
        record = json.loads(metadata[METADATA_KEY])
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{path}: the {METADATA_KEY!r} record is not valid JSON: {error}") from None
    if record.get("format") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: adapter file format {record.get('format')!r}, this geoadapt reads "
                              f"format {FORMAT_VERSION}")
    return tensors, record


def _check_same_backbone(model: GeometryBackbone, saved: Mapping[str, Any], path: Path) -> None:
    own = backbone_identity(model)
    if own["family"] != saved["family"] or own["preset"] != saved["preset"]:
        raise CheckpointError(f"adapter file {path} was trained on backbone preset {saved['preset']!r} (family "
                              f"{saved['family']!r}), but the model is {own['preset']!r} (family {own['family']!r}); "
                              f"create the model with geoadapt.create_backbone({saved['preset']!r})")
    if own["config"] != saved["config"]:
        keys = sorted(set(own["config"]) | set(saved["config"]))
        differing = [f"{key}: file {saved['config'].get(key)!r} vs model {own['config'].get(key)!r}"
                     for key in keys if own["config"].get(key) != saved["config"].get(key)]
        raise CheckpointError(f"adapter file {path} was trained on preset {saved['preset']!r} with a different "
                              f"config: {'; '.join(differing)}")


def reattach(model: GeometryBackbone, entries: List[Mapping[str, Any]]) -> None:
    """Attach the adapters a file's record lists (``[{"kind", "config"}, ...]``) to ``model``, in their order."""
    for entry in entries:
        try:
            spec = adapter_spec(entry["kind"])
        except KeyError as error:
            raise CheckpointError(f"the file holds an adapter geoadapt does not know: {error}") from None
        install_adapter(model, spec.name, spec.config_of(entry["config"]))


def _copy_adapter_tensors(model: GeometryBackbone, tensors: Mapping[str, torch.Tensor], path: Path) -> None:
    """Copy an adapter file's ``tensors`` into the adapters attached to ``model``; every key must fit exactly."""
    own = dict(model.state_dict(keep_vars=True))
    expected = adapter_state_dict(model)
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    mismatched = [f"{key}: file {list(tensors[key].shape)} vs model {list(expected[key].shape)}"
                  for key in expected if key in tensors and tensors[key].shape != expected[key].shape]
    if missing or unexpected or mismatched:
        parts = [f"adapter file {path} does not fit the attached adapters:"]
        for label, keys in (("missing", missing), ("unexpected", unexpected), ("shape mismatch", mismatched)):
            if keys:
                more = f" ... (+{len(keys) - 10} more)" if len(keys) > 10 else ""
                parts.append(f"  {len(keys)} {label}: {', '.join(keys[:10])}{more}")
        raise CheckpointError("\n".join(parts))
    with torch.no_grad():
        for key, value in tensors.items():
            own[key].copy_(value)


def load_adapter_weights(model: GeometryBackbone, path: PathLike) -> GeometryBackbone:
    """Load the weights of the adapter file ``path`` into the same adapters, attached to ``model`` already.

    For a model built from a recipe (``geoadapt.recipe.build_model``): its adapters come from the registry, the
    file only supplies their trained weights. Adapter kinds, backbone and every tensor must match.

    Raises:
        CheckpointError: another backbone, other adapter kinds, or tensors that do not fit.
    """
    check_backbone(model, "load_adapter_weights")
    path = Path(path)
    tensors, record = read_adapter_file(path)
    _check_same_backbone(model, record["backbone"], path)
    kinds = [entry["kind"] for entry in record["adapters"]]
    attached = list(model_state(model).adapters)
    if kinds != attached:
        raise CheckpointError(f"adapter file {path} holds adapters {kinds}, the model has {attached} attached")
    _copy_adapter_tensors(model, tensors, path)
    return model


def load_adapters(model: GeometryBackbone, path: PathLike) -> GeometryBackbone:
    """Re-attach the adapters saved in ``path`` to the fresh base ``model`` and load their weights, in place.

    ``model`` must be built like the one that was saved (same preset and config, base weights loaded) and carry no
    adapter yet.

    Returns:
        ``model``.

    Raises:
        CheckpointError: not an adapter file, another backbone preset / config, or tensors that do not fit (the
            message lists missing, unexpected and mis-shaped keys).
        ValueError: ``model`` has adapters attached already.
    """
    check_backbone(model, "load_adapters")
    path = Path(path)
    tensors, record = read_adapter_file(path)
    state = model_state(model)
    if state.adapters or state.merged:
        raise ValueError(f"load_adapters needs a fresh base model, but this one has "
                         f"{', '.join({**state.adapters, **state.merged})} attached already")
    _check_same_backbone(model, record["backbone"], path)
    reattach(model, record["adapters"])
    _copy_adapter_tensors(model, tensors, path)
    logger.info("loaded %d adapter tensors (%s) from %s", len(tensors),
                ", ".join(entry["kind"] for entry in record["adapters"]), path)
    return model


def merge_adapters(model: GeometryBackbone) -> GeometryBackbone:
    """Fold every attached adapter that can be merged (LoRA) into the base weights, in place; the others stay.

    Afterwards a merged LoRA's layers are plain ``nn.Linear`` again, so the backbone runs at base speed and its
    base state-dict keys are the checkpoint's. A merged adapter's record moves to ``model_state(model).merged``.

    Returns:
        ``model`` (unchanged when no attached adapter can be merged).
    """
    check_backbone(model, "merge_adapters")
    state = model_state(model)
    for spec in [spec for spec in attached_specs(model) if spec.merge is not None]:
        spec.merge(model)
        state.merged[spec.name] = state.adapters.pop(spec.name)
    return model
