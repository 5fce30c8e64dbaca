"""The run folder: what a finished training run leaves so that :func:`load_run` brings back exactly its model.

The model itself is built by :func:`geoadapt.recipe.build_model`, the one recipe -> model path.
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

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Union

import torch

from .adapters import base_state_dict, is_adapter_key
from .backbone_base import GeometryBackbone
from .files import atomic_target
from .model_state import model_state
from .recipe import RecipeConfig, build_model, load_recipe
from .weights import CheckpointError, resolve_pretrained, unshared_tensors

__all__ = ["build_model", "save_run", "open_run", "load_run", "FinishedRun", "RUN_MANIFEST", "RUN_FORMAT"]

logger = logging.getLogger(__name__)

PathLike = Union[str, Path]
RUN_FORMAT = 1
RUN_MANIFEST = "run.json"
RECIPE_FILE = "recipe.yaml"
ADAPTER_FILE = "adapters.safetensors"
BASE_FILE = "backbone.safetensors"


def _trained_base_state(model: GeometryBackbone, store_all: bool) -> Dict[str, torch.Tensor]:
    """The base entries a run must store (backbone key names): all of them, or the trained parameters + buffers."""
    base = base_state_dict(model)
    if store_all:
        return base
    trained = {name.replace(".base_layer.", ".") for name, p in model.named_parameters()
               if p.requires_grad and not is_adapter_key(model, name)}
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
class FinishedRun:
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


def open_run(run: PathLike) -> FinishedRun:
    """Read and check the run folder ``run``; raises CheckpointError naming the first missing file."""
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
    return FinishedRun(path=folder, recipe=recipe,
                     pretrained=_check_pretrained(manifest["pretrained"], manifest_path),
                     base_weights=files.get("base"), adapter_file=files.get("adapters"))


def load_run(run: Union[PathLike, FinishedRun], device: Optional[Union[str, torch.device]] = None) -> GeometryBackbone:
    """Exactly the model the run ``run`` trained, in eval mode, with ``model_state(model).recipe`` its recipe.

    Raises:
        geoadapt.weights.CheckpointError: an incomplete run folder (naming the missing file), or base weights
            that are missing or changed.
    """
    folder = run if isinstance(run, FinishedRun) else open_run(run)
    model = build_model(folder.recipe, pretrained=folder.pretrained, base_weights=folder.base_weights,
                        adapter_file=folder.adapter_file)
    state = model_state(model)
    state.recipe = folder.recipe
    state.description = f"run {folder.path}: {state.description}"
    model = model.eval()
    return model if device is None else model.to(device)
