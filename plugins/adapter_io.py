"""Which parameters are adapters, and saving, loading and merging them.

Every ``attach_*`` function records its configuration in ``model.adapter_configs`` (an ordered dict, attach order)
and leaves exactly the adapter parameters trainable: LoRA's ``lora_*`` parameters (peft's prefix) and everything
under a :class:`~geoadapt.backbone.FeatureInjector`'s prefix (``drm.*``). That rule alone decides what trains and
what an adapter file holds.

An adapter file is a safetensors file of only those tensors (their model state-dict keys, unchanged), with a JSON
record in the safetensors metadata under the key ``"geoadapt"``::

    {"format": 1,
     "backbone": {"family": "dust3r", "preset": "dust3r_vitl_224_linear", "config": {...}},
     "adapters": [{"kind": "lora", "config": {...}}, {"kind": "drm", "config": {...}}]}
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Union

import torch
from torch import nn

from geoadapt.backbone import FeatureInjector, GeometryBackbone
from geoadapt.files import atomic_target
from geoadapt.weights import CheckpointError

__all__ = [
    "attached_adapters",
    "adapter_state_dict",
    "base_state_dict",
    "mark_only_adapters_trainable",
    "save_adapters",
    "load_adapters",
    "load_adapter_weights",
    "merge_adapters",
]

logger = logging.getLogger(__name__)

PathLike = Union[str, os.PathLike]

FORMAT_VERSION = 1
METADATA_KEY = "geoadapt"
LORA_PREFIX = "lora_"


def attached_adapters(model: nn.Module) -> Dict[str, Dict[str, Any]]:
    """The configurations of the adapters attached to ``model``, by kind, in attach order (a copy)."""
    return dict(getattr(model, "adapter_configs", {}))


def record_adapter(model: nn.Module, kind: str, config: Dict[str, Any]) -> None:
    """Note that an adapter of ``kind`` with the JSON-able ``config`` is attached (called by the attach functions)."""
    records = attached_adapters(model)
    records[kind] = config
    model.adapter_configs = records


def check_not_attached(model: nn.Module, kind: str) -> None:
    """Raise ValueError if an adapter of ``kind`` is attached to ``model`` already."""
    if kind in attached_adapters(model):
        raise ValueError(f"a {kind!r} adapter is attached to this {type(model).__name__} already "
                         f"(config {attached_adapters(model)[kind]}); attach each adapter once, to a fresh model")


def check_backbone(model: object, function: str) -> None:
    if not isinstance(model, GeometryBackbone):
        raise TypeError(f"{function} expects a geoadapt GeometryBackbone (from geoadapt.create_backbone), "
                        f"got {type(model).__name__}")


def injector_prefixes(model: nn.Module) -> List[str]:
    """The names of the feature injectors (DRM, ...) attached to ``model``: the prefixes of their parameters."""
    return [name for name, child in model.named_children() if isinstance(child, FeatureInjector)]


def _is_adapter_key(key: str, prefixes: List[str]) -> bool:
    parts = key.split(".")
    return parts[0] in prefixes or any(part.startswith(LORA_PREFIX) for part in parts)


def mark_only_adapters_trainable(model: nn.Module) -> None:
    """Adapter parameters require grad, every other parameter of ``model`` does not."""
    prefixes = injector_prefixes(model)
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(_is_adapter_key(name, prefixes))


def adapter_state_dict(model: nn.Module) -> Dict[str, torch.Tensor]:
    """The entries of ``model.state_dict()`` that belong to adapters (LoRA and feature injectors)."""
    prefixes = injector_prefixes(model)
    return {key: value for key, value in model.state_dict().items() if _is_adapter_key(key, prefixes)}


def base_state_dict(model: nn.Module) -> Dict[str, torch.Tensor]:
    """The entries of ``model.state_dict()`` that are the backbone's own, under its checkpoint names.

    peft keeps a wrapped layer's weight as ``<name>.base_layer.weight``; that component is dropped, so the keys
    are the ones a fresh backbone (and its official checkpoint) has, whether LoRA is attached or not.
    """
    prefixes = injector_prefixes(model)
    return {key.replace(".base_layer.", "."): value for key, value in model.state_dict().items()
            if not _is_adapter_key(key, prefixes)}


def _jsonable(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples become lists), so records compare equal after a round trip."""
    return json.loads(json.dumps(value, default=str))


def backbone_identity(model: GeometryBackbone) -> Dict[str, Any]:
    return {"family": model.family, "preset": model.preset, "config": _jsonable(model.config)}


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
    merged = getattr(model, "merged_adapters", {})
    if merged:
        raise ValueError(f"{', '.join(merged)} was merged into the base weights of this model, so an adapter file "
                         "cannot restore it; call save_adapters before merge_adapters (or save the full state_dict)")
    records = attached_adapters(model)
    if not records:
        raise ValueError("save_adapters: no adapter is attached to this model (use geoadapt.attach_lora / "
                         "geoadapt.attach_drm first)")
    from safetensors.torch import save_file

    tensors = {key: value.detach().to("cpu").contiguous() for key, value in adapter_state_dict(model).items()}
    record = {"format": FORMAT_VERSION, "backbone": backbone_identity(model),
              "adapters": [{"kind": kind, "config": config} for kind, config in records.items()]}
    path = Path(path)
    with atomic_target(path) as temporary:
        save_file(tensors, str(temporary), metadata={METADATA_KEY: json.dumps(record)})
    logger.info("saved %d adapter tensors (%s) to %s", len(tensors), ", ".join(records), path)
    if peft_folder is not None:
        _save_peft_lora(model, Path(peft_folder))
    return path


def _save_peft_lora(model: GeometryBackbone, folder: Path) -> None:
    """LoRA in peft's own layout: its config (``LoraConfig.save_pretrained``) and the tensors under the names
    ``get_peft_model_state_dict`` gives a ``PeftModel`` (``base_model.model.<module>.lora_A.weight``)."""
    from safetensors.torch import save_file

    config = getattr(model, "peft_config", {}).get("default")
    if config is None:
        raise ValueError("save_adapters(peft_folder=...): no LoRA is attached, so there is nothing peft can read")
    config.base_model_name_or_path = model.preset
    config.save_pretrained(str(folder))
    tensors = {f"base_model.model.{key.replace('.default.', '.')}": value.detach().cpu().contiguous()
               for key, value in model.state_dict().items() if any(part.startswith(LORA_PREFIX)
                                                                   for part in key.split("."))}
    with atomic_target(folder / "adapter_model.safetensors") as temporary:
        save_file(tensors, str(temporary), metadata={"format": "pt"})
    logger.info("saved LoRA for peft (%d tensors) to %s", len(tensors), folder)


def read_adapter_file(path: PathLike) -> tuple:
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


def reattach(model: GeometryBackbone, kind: str, config: Mapping[str, Any]) -> None:
    from geoadapt.plugins.drm import DRMConfig, install_drm
    from geoadapt.plugins.lora import LoraAdapterConfig, install_lora

    if kind == "lora":
        install_lora(model, LoraAdapterConfig.from_record(config))
    elif kind == "drm":
        install_drm(model, DRMConfig.from_record(config))
    else:
        raise CheckpointError(f"adapter file holds an adapter of unknown kind {kind!r} (known: lora, drm)")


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

    For a model built from a recipe (``geoadapt.run.build_model``): its adapters come from the registry, the
    file only supplies their trained weights. Adapter kinds, backbone and every tensor must match.

    Raises:
        CheckpointError: another backbone, other adapter kinds, or tensors that do not fit.
    """
    check_backbone(model, "load_adapter_weights")
    path = Path(path)
    tensors, record = read_adapter_file(path)
    _check_same_backbone(model, record["backbone"], path)
    kinds = [entry["kind"] for entry in record["adapters"]]
    if kinds != list(attached_adapters(model)):
        raise CheckpointError(f"adapter file {path} holds adapters {kinds}, the model has "
                              f"{list(attached_adapters(model))} attached")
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
    if attached_adapters(model) or getattr(model, "merged_adapters", {}):
        raise ValueError(f"load_adapters needs a fresh base model, but this one has "
                         f"{', '.join({**attached_adapters(model), **getattr(model, 'merged_adapters', {})})} "
                         "attached already")
    _check_same_backbone(model, record["backbone"], path)
    for entry in record["adapters"]:
        reattach(model, entry["kind"], entry["config"])
    _copy_adapter_tensors(model, tensors, path)
    logger.info("loaded %d adapter tensors (%s) from %s", len(tensors),
                ", ".join(entry["kind"] for entry in record["adapters"]), path)
    return model


def merge_adapters(model: GeometryBackbone) -> GeometryBackbone:
    """Fold LoRA into the base weights (peft's merge), in place, leaving the DRM attached.

    Afterwards every LoRA-wrapped layer is a plain ``nn.Linear`` again, so the backbone runs at base speed and its
    base state-dict keys are the checkpoint's. The LoRA record moves to ``model.merged_adapters``.

    Returns:
        ``model`` (unchanged when no LoRA is attached).
    """
    check_backbone(model, "merge_adapters")
    from peft.tuners.tuners_utils import BaseTunerLayer

    wrapped = [name for name, module in model.named_modules() if isinstance(module, BaseTunerLayer)]
    if not wrapped:
        logger.info("merge_adapters: no LoRA layer to merge")
        return model
    for name in wrapped:
        layer = model.get_submodule(name)
        layer.merge()
        parent_name, _, child_name = name.rpartition(".")
        setattr(model.get_submodule(parent_name), child_name, layer.get_base_layer())
    del model.peft_config
    records = attached_adapters(model)
    model.merged_adapters = {**getattr(model, "merged_adapters", {}), "lora": records.pop("lora")}
    model.adapter_configs = records
    logger.info("merged LoRA into %d layers", len(wrapped))
    return model
