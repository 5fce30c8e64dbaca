"""From a recipe to its model, and the run folder that brings back exactly the model that trained.

:func:`build_model` is the one place a recipe becomes a model: training, ``geoadapt eval`` / ``infer``,
:func:`load_run` and :func:`geoadapt.export_run` all go through it. The order keeps pretrained weights intact:
backbone with its pretrained weights -> the run's stored base weights, if any -> adapters in recipe order (fresh,
or re-attached from an adapter file) -> freeze the base (``backbone.freeze``) -> unfreeze ``backbone.trainable``.

A finished training run leaves a folder that :func:`load_run` rebuilds the model from::

    RUN/recipe.yaml           the resolved recipe
    RUN/run.json              the manifest (written last: a run without it did not finish)
    RUN/adapters.safetensors  LoRA + DRM (geoadapt.save_adapters), when the recipe has adapters
    RUN/backbone.safetensors  the base weights that trained, under the backbone's own key names; the whole base
                              when it started from random weights (there is no file to rebuild it from)

Frozen base weights are not copied: the manifest names the pretrained file they came from, with its size, and a
missing or changed file is refused.
"""

from __future__ import annotations

import fnmatch
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Union

import torch
from torch import nn

from .backbone import GeometryBackbone
from .files import atomic_target
from .registry import ADAPTERS
from .train.config import RecipeConfig, RecipeError
from .weights import CheckpointError, resolve_pretrained, unshared_tensors

__all__ = ["build_model", "save_run", "open_run", "load_run", "RunFolder", "RUN_MANIFEST", "RUN_FORMAT"]

logger = logging.getLogger(__name__)

PathLike = Union[str, Path]
RUN_FORMAT = 1
RUN_MANIFEST = "run.json"
RECIPE_FILE = "recipe.yaml"
ADAPTER_FILE = "adapters.safetensors"
BASE_FILE = "backbone.safetensors"


def load_base_subset(model: nn.Module, tensors: Mapping[str, torch.Tensor], source: str) -> None:
    """Copy ``tensors`` (backbone key names) into ``model``; a key it lacks or a shape that differs is an error."""
    own = model.state_dict()
    unknown = sorted(set(tensors) - set(own))
    mismatched = [f"{key}: file {list(tensors[key].shape)} vs model {list(own[key].shape)}"
                  for key in tensors if key in own and tensors[key].shape != own[key].shape]
    if unknown or mismatched:
        raise CheckpointError(f"{source} does not fit {type(model).__name__}: unknown keys {unknown[:5]} "
                              f"({len(unknown)}), shape mismatches {mismatched[:5]} ({len(mismatched)})")
    with torch.no_grad():
        for key, value in tensors.items():
            own[key].copy_(value)


def _attach_adapters(model: GeometryBackbone, recipe: RecipeConfig, adapter_file: Optional[PathLike]) -> str:
    """The recipe's adapters, with the trained weights of ``adapter_file`` if given; returns a phrase for the logs.

    A recipe without adapters takes the file's own (re-attached from its record, ``geoadapt.load_adapters``).
    """
    from .plugins.adapter_io import load_adapter_weights, load_adapters

    for adapter in recipe.adapters:
        attached = ADAPTERS.get(adapter.name)(model, **adapter.options)
        if attached is not model:
            raise TypeError(f"adapter {adapter.name!r} returned a new object; attach functions modify the "
                            "model in place and return it")
    if adapter_file is None:
        return " + untrained recipe adapters (identity at initialisation)" if recipe.adapters else ""
    (load_adapter_weights if recipe.adapters else load_adapters)(model, adapter_file)
    return f" + adapters {adapter_file}"


def _set_trainable(model: GeometryBackbone, recipe: RecipeConfig, base_ids: set) -> None:
    """Freeze the base as ``backbone.freeze`` says, then unfreeze the ``backbone.trainable`` patterns."""
    spec = recipe.backbone
    named_base = [(name, p) for name, p in model.named_parameters() if id(p) in base_ids]
    if spec.freeze:
        # An adapter must not unfreeze base weights behind the recipe's back (peft, e.g., re-marks them).
        for _, parameter in named_base:
            parameter.requires_grad_(False)
    for pattern in spec.trainable:
        matched = [p for name, p in named_base if fnmatch.fnmatch(name, pattern)]
        if not matched:
            raise RecipeError(f"recipe key backbone.trainable: pattern {pattern!r} matches no parameter of "
                              f"{spec.name}; names look like {named_base[0][0] if named_base else '(none)'}")
        for parameter in matched:
            parameter.requires_grad_(True)


def build_model(recipe: RecipeConfig, device: Optional[torch.device] = None, *, pretrained: Optional[str] = None,
                base_weights: Optional[PathLike] = None, adapter_file: Optional[PathLike] = None) -> GeometryBackbone:
    """The recipe's backbone with its weights and adapters, frozen as the recipe says (module docstring).

    Args:
        recipe: a checked recipe.
        device: where to put it (default: where it was built, the CPU).
        pretrained: base weights instead of the recipe's ``backbone.pretrained``.
        base_weights: a safetensors file of base tensors (backbone key names) loaded over them: a run's
            ``backbone.safetensors``.
        adapter_file: trained adapters (``geoadapt.save_adapters``) instead of fresh ones.

    Returns:
        the model, with ``model.base_parameter_ids`` (what counts as "base" in reports and checkpoints) and
        ``model.description`` (a one-line account of its weights).
    """
    from .factory import create_backbone
    from .train.build import check_input_size

    spec = recipe.backbone
    weights = pretrained or spec.pretrained
    model = create_backbone(spec.name, pretrained=weights, **spec.config)
    description = f"{spec.name} ({weights or 'random init'})"
    if base_weights is not None:
        from safetensors.torch import load_file

        load_base_subset(model, load_file(str(base_weights)), str(base_weights))
        description += f" + trained base weights {base_weights}"
    base_ids = {id(p) for p in model.parameters()}
    description += _attach_adapters(model, recipe, adapter_file)
    _set_trainable(model, recipe, base_ids)
    if spec.gradient_checkpointing:
        setter = getattr(model, "set_gradient_checkpointing", None)
        if setter is None:
            raise RecipeError(f"recipe key backbone.gradient_checkpointing: backbone {spec.name!r} "
                              f"({type(model).__name__}) does not define set_gradient_checkpointing(enabled)")
        setter(True)
    model.base_parameter_ids = base_ids
    model.description = description
    check_input_size(recipe, getattr(model, "patch_size", None))
    return model if device is None else model.to(device)


def _trained_base_state(model: GeometryBackbone, store_all: bool) -> Dict[str, torch.Tensor]:
    """The base entries a run must store (backbone key names): all of them, or the trained parameters + buffers."""
    from .plugins.adapter_io import base_state_dict

    base = base_state_dict(model)
    if store_all:
        return base
    base_ids = getattr(model, "base_parameter_ids", set())
    trained = {name.replace(".base_layer.", ".") for name, p in model.named_parameters()
               if id(p) in base_ids and p.requires_grad}
    parameters = {name.replace(".base_layer.", ".") for name, p in model.named_parameters()}
    return {key: value for key, value in base.items() if key in trained or key not in parameters}


def _size_on_disk(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.is_dir() else path.stat().st_size


def _pretrained_record(pretrained: Optional[str]) -> Optional[Dict[str, Any]]:
    if pretrained is None or pretrained == "bundled":
        return None if pretrained is None else {"path": "bundled", "bytes": None}
    path = resolve_pretrained(pretrained).resolve()
    return {"path": str(path), "bytes": _size_on_disk(path)}


def save_run(model: GeometryBackbone, recipe: RecipeConfig, out_dir: PathLike) -> Path:
    """Write what :func:`load_run` needs beside ``out_dir/recipe.yaml`` (module docstring); returns the manifest.

    Every file is written atomically, and the manifest last, so a run folder with a manifest is complete.
    """
    import yaml
    from safetensors.torch import save_file

    from .plugins.adapter_io import save_adapters

    out_dir = Path(out_dir)
    with atomic_target(out_dir / RECIPE_FILE) as temporary:
        temporary.write_text(yaml.safe_dump(recipe.to_dict(), sort_keys=False))
    spec = recipe.backbone
    store_all = spec.pretrained is None or not spec.freeze
    base = _trained_base_state(model, store_all) if store_all or spec.trainable else {}
    stored = ("all" if store_all else "trained") if base else None
    if base:
        with atomic_target(out_dir / BASE_FILE) as temporary:
            save_file(unshared_tensors(base), str(temporary),
                      metadata={"preset": str(model.preset), "stored": stored})
    if recipe.adapters:
        save_adapters(model, out_dir / ADAPTER_FILE)
    manifest = {"format": RUN_FORMAT, "recipe": RECIPE_FILE, "recipe_name": recipe.name,
                "pretrained": _pretrained_record(spec.pretrained),
                "base": BASE_FILE if base else None, "base_stored": stored,
                "adapters": ADAPTER_FILE if recipe.adapters else None}
    with atomic_target(out_dir / RUN_MANIFEST) as temporary:
        temporary.write_text(json.dumps(manifest, indent=2) + "\n")
    logger.info("run saved to %s (base: %s, adapters: %s)", out_dir, manifest["base_stored"] or "pretrained file",
                manifest["adapters"] or "none")
    return out_dir / RUN_MANIFEST


@dataclass
class RunFolder:
    """A finished run's folder, checked complete: its recipe and the files the model is rebuilt from."""

    path: Path
    recipe: RecipeConfig
    pretrained: Optional[str]
    base_weights: Optional[Path]
    adapter_file: Optional[Path]


def _check_pretrained(record: Optional[Mapping[str, Any]], manifest: Path) -> Optional[str]:
    if record is None or record["path"] == "bundled":
        return None if record is None else "bundled"
    path = Path(record["path"])
    if not path.exists():
        raise CheckpointError(f"run {manifest.parent}: the base weights it trained from, {path} (named in "
                              f"{manifest}), do not exist; put the file back at that path")
    size = _size_on_disk(path)
    if record.get("bytes") is not None and size != record["bytes"]:
        raise CheckpointError(f"run {manifest.parent}: base weights {path} have {size} bytes, the run trained "
                              f"from {record['bytes']} bytes (named in {manifest}): another file is at that path")
    return str(path)


def open_run(run: PathLike) -> RunFolder:
    """Read and check the run folder ``run``; raises CheckpointError naming the first missing file."""
    from .recipe import load_recipe

    folder = Path(run)
    manifest_path = folder / RUN_MANIFEST
    if not folder.is_dir():
        raise CheckpointError(f"run folder {folder} does not exist")
    if not manifest_path.is_file():
        raise CheckpointError(f"run folder {folder} is incomplete: {manifest_path} is missing (training writes it "
                              "last, when it finishes)")
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("format") != RUN_FORMAT:
        raise CheckpointError(f"{manifest_path}: run format {manifest.get('format')!r}, this geoadapt reads "
                              f"format {RUN_FORMAT}")
    files = {key: folder / manifest[key] for key in ("recipe", "base", "adapters") if manifest.get(key)}
    for key, path in files.items():
        if not path.is_file():
            raise CheckpointError(f"run folder {folder} is incomplete: {path} ({key}, named in {manifest_path}) "
                                  "is missing")
    recipe = load_recipe(files["recipe"])
    recipe.name = manifest.get("recipe_name", recipe.name)
    return RunFolder(path=folder, recipe=recipe,
                     pretrained=_check_pretrained(manifest["pretrained"], manifest_path),
                     base_weights=files.get("base"), adapter_file=files.get("adapters"))


def load_run(run: Union[PathLike, RunFolder], device: Optional[Union[str, torch.device]] = None) -> GeometryBackbone:
    """Exactly the model the run ``run`` trained, in eval mode, with ``model.recipe`` its recipe.

    Raises:
        geoadapt.weights.CheckpointError: an incomplete run folder (naming the missing file), or base weights
            that are missing or changed.
    """
    folder = run if isinstance(run, RunFolder) else open_run(run)
    model = build_model(folder.recipe, pretrained=folder.pretrained, base_weights=folder.base_weights,
                        adapter_file=folder.adapter_file)
    model.recipe = folder.recipe
    model.description = f"run {folder.path}: {model.description}"
    model = model.eval()
    return model if device is None else model.to(device)
