"""From a checked :class:`~geoadapt.recipe.schema.RecipeConfig` to its parts, through the registries.

:func:`build_model` is the one place a recipe becomes a model: training, ``geoadapt eval`` / ``infer``, the demo,
:func:`geoadapt.load_run` and :func:`geoadapt.export_run` all go through it (and eval's ``--backbone`` through
:func:`build_backbone`, its recipe-free half). The order keeps pretrained weights intact: backbone with its
pretrained weights -> a run's stored base weights, if any -> adapters in recipe order (fresh, or re-attached from an
adapter file) -> freeze the base (``backbone.freeze``) -> unfreeze ``backbone.trainable``.
:func:`check_components` validates every component name and option before any of them is built; the trainer then
opens the data first (cheap, and it checks the files), then builds the model and the objective.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import inspect
import typing
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

import torch
from torch import nn

from ..adapters import adapter_spec, is_adapter_key
from ..backbone_base import GeometryBackbone
from ..model_state import model_state
from ..registry import BACKBONES, DATASETS, OBJECTIVES, PROTOCOLS
from ..weights import CheckpointError
from .schema import AdapterConfig, BackboneConfig, RecipeConfig, RecipeError

__all__ = ["check_component_options", "check_components", "check_input_size", "build_objective", "build_dataset",
           "build_model", "build_backbone", "load_base_subset"]

PathLike = Union[str, Path]



def _accepted_keywords(target: Callable[..., Any], skip: int) -> Optional[List[str]]:
    """Keyword names ``target`` accepts after its first ``skip`` positional parameters; None if it takes **kwargs."""
    signature = inspect.signature(target)
    parameters = list(signature.parameters.values())[skip:]
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return [p.name for p in parameters if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                                      inspect.Parameter.KEYWORD_ONLY)]


def _config_dataclass(target: Callable[..., Any]) -> Optional[type]:
    """The component's config dataclass: its ``config_class``, or the annotation of its ``config`` parameter."""
    declared = getattr(target, "config_class", None)
    if declared is not None:
        return declared
    function = target.__init__ if isinstance(target, type) else target
    try:
        annotation = typing.get_type_hints(function).get("config")
    except Exception:  # annotations that cannot be resolved: fall back to the signature alone
        return None
    if typing.get_origin(annotation) is typing.Union:
        annotation = next((a for a in typing.get_args(annotation) if a is not type(None)), None)
    return annotation if dataclasses.is_dataclass(annotation) else None


def check_component_options(target: Callable[..., Any], options: Dict[str, Any], place: str, *,
                            skip: int = 0, reserved: Sequence[str] = ()) -> None:
    """Raise RecipeError for an option ``target`` does not accept, naming ``place`` and the close valid names.

    The valid names are the keyword parameters of ``target`` (a function, or a class's ``__init__``) or, where it
    takes ``**options``, the fields of its config dataclass (``config_class`` or the type of its ``config``
    parameter). That dataclass is also instantiated with the options, so its ``__post_init__`` range checks run
    before anything is built.
    """
    config_class = _config_dataclass(target)
    function = target.__init__ if isinstance(target, type) else target
    valid = _accepted_keywords(function, skip + (1 if isinstance(target, type) else 0))
    if valid is None and config_class is not None:
        valid = [f.name for f in dataclasses.fields(config_class)]
    if valid is not None:
        valid = [name for name in valid if name not in reserved]
        for key in options:
            if key not in valid:
                close = difflib.get_close_matches(key, valid, n=3, cutoff=0.6)
                hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
                raise RecipeError(f"unknown recipe key {place}.{key}.{hint} Valid keys of {place}: "
                                  f"{', '.join(valid) or '(none)'}")
    if config_class is not None and set(options) <= {f.name for f in dataclasses.fields(config_class)}:
        try:
            config_class(**options)
        except (TypeError, ValueError) as error:
            raise RecipeError(f"recipe section {place}: {error}") from None


def _objective_class(name: str) -> Any:
    """The objective class registered as ``name`` (recipe ``objective.name``)."""
    return OBJECTIVES.get(name)


def _check_protocol(name: str) -> None:
    """``eval.protocol``: ``all`` or a protocol of :data:`~geoadapt.registry.PROTOCOLS` (KeyError naming the key)."""
    from .. import eval as _registers_the_protocols  # noqa: F401

    if name != "all":
        try:
            PROTOCOLS.get(name)
        except KeyError as error:
            raise KeyError(f"eval.protocol: {error.args[0]} (or 'all')") from None


def check_components(recipe: RecipeConfig) -> None:
    """Every registry name exists and every component option is accepted; raises RecipeError otherwise."""
    try:
        BACKBONES.get(recipe.backbone.name)
        adapters = [adapter_spec(adapter.name).attach for adapter in recipe.adapters]
        objective = _objective_class(recipe.objective.name)
        dataset = DATASETS.get(recipe.data.name)
        _check_protocol(recipe.eval.protocol)
    except KeyError as error:
        raise RecipeError(f"recipe {recipe.name!r}: {error}") from None
    for index, (adapter, fn) in enumerate(zip(recipe.adapters, adapters)):
        check_component_options(fn, adapter.options, f"adapters[{index}].{adapter.name}", skip=1)
    check_component_options(objective, recipe.objective.options, "objective")
    check_component_options(dataset.open, recipe.data.options, "data", skip=1, reserved=("split",))


def check_input_size(recipe: RecipeConfig, patch_size: Optional[int]) -> None:
    """Raise RecipeError naming ``data.size`` when a side it fixes is not a multiple of the backbone's patch size
    (the first step would fail inside the patch embedding); ``data.patch_size`` crops to multiples instead."""
    size = recipe.data.options.get("size")
    if not patch_size or size is None or recipe.data.options.get("patch_size"):
        return
    sides = [size] if isinstance(size, int) else list(size)
    for side in sides:
        if side % patch_size:
            lower = max(patch_size, side // patch_size * patch_size)
            raise RecipeError(f"recipe key data.size: {size} has side {side}, not a multiple of backbone "
                              f"{recipe.backbone.name!r}'s patch size {patch_size} (nearest: {lower} or "
                              f"{lower + patch_size}); or set data.patch_size: {patch_size} to crop to multiples")


def build_objective(recipe: RecipeConfig) -> nn.Module:
    """The registered objective with the recipe's weights; checks that it has the Objective contract."""
    objective = _objective_class(recipe.objective.name)(**recipe.objective.options)
    phases = getattr(objective, "phases", None)
    if not isinstance(phases, tuple) or not phases or not all(isinstance(p, str) for p in phases):
        raise TypeError(f"objective {recipe.objective.name!r} must define phases: a non-empty tuple of names")
    for method in ("parameter_groups", "forward"):
        if not callable(getattr(objective, method, None)):
            raise TypeError(f"objective {recipe.objective.name!r} lacks {method}()")
    return objective


def build_dataset(recipe: RecipeConfig, split: Union[None, str, List[str]] = None) -> torch.utils.data.Dataset:
    """The recipe's data set opened on ``split`` (default: ``data.split``)."""
    spec = DATASETS.get(recipe.data.name)
    split = split or recipe.data.split
    try:
        return spec.open(recipe.data.root, split=split, **recipe.data.options)
    except (TypeError, ValueError) as error:
        raise RecipeError(f"recipe section data ({recipe.data.name!r}, root {recipe.data.root!r}, split {split!r}): "
                          f"{error}") from error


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


def _attach_adapters(model: GeometryBackbone, adapters: Sequence[AdapterConfig],
                     adapter_file: Optional[PathLike]) -> str:
    """The recipe's adapters, with the trained weights of ``adapter_file`` if given; returns a phrase for the logs.

    Without recipe adapters the file's own are re-attached from its record (``geoadapt.load_adapters``).
    """
    from ..plugins.adapter_io import load_adapter_weights, load_adapters

    for adapter in adapters:
        attached = adapter_spec(adapter.name).attach(model, **adapter.options)
        if attached is not model:
            raise TypeError(f"adapter {adapter.name!r} returned a new object; attach functions modify the "
                            "model in place and return it")
    if adapter_file is None:
        return " + untrained recipe adapters (identity at initialisation)" if adapters else ""
    (load_adapter_weights if adapters else load_adapters)(model, adapter_file)
    return f" + adapters {adapter_file}"


def _set_trainable(model: GeometryBackbone, spec: BackboneConfig) -> None:
    """Freeze the base as ``backbone.freeze`` says, then unfreeze the ``backbone.trainable`` patterns."""
    named_base = [(name, p) for name, p in model.named_parameters() if not is_adapter_key(model, name)]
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


def _enable_gradient_checkpointing(model: GeometryBackbone, spec: BackboneConfig) -> None:
    """``backbone.gradient_checkpointing``: the backbone's own switch, or an error naming the key."""
    setter = getattr(model, "set_gradient_checkpointing", None)
    if setter is None:
        raise RecipeError(f"recipe key backbone.gradient_checkpointing: backbone {spec.name!r} "
                          f"({type(model).__name__}) does not define set_gradient_checkpointing(enabled)")
    setter(True)


def build_backbone(spec: BackboneConfig, adapters: Sequence[AdapterConfig] = (), *,
                   pretrained: Optional[str] = None, base_weights: Optional[PathLike] = None,
                   adapter_file: Optional[PathLike] = None) -> GeometryBackbone:
    """The backbone ``spec`` names with its weights and ``adapters``, frozen as ``spec`` says (module docstring).

    Args:
        spec: the recipe's ``backbone:`` section (or one made for a preset: ``BackboneConfig(name=...)``).
        adapters: the recipe's ``adapters:`` entries, attached in order.
        pretrained: base weights instead of ``spec.pretrained``.
        base_weights: a safetensors file of base tensors (backbone key names) loaded over them: a run's
            ``backbone.safetensors``.
        adapter_file: trained adapters (``geoadapt.save_adapters``) instead of fresh ones; without ``adapters``,
            the file's own are attached.

    Returns:
        the model on the CPU, with ``model_state(model).description`` a one-line account of its weights.
    """
    from ..factory import create_backbone

    weights = pretrained or spec.pretrained
    model = create_backbone(spec.name, pretrained=weights, **spec.config)
    description = f"{spec.name} ({weights or 'random init'})"
    if base_weights is not None:
        from safetensors.torch import load_file

        load_base_subset(model, load_file(str(base_weights)), str(base_weights))
        description += f" + trained base weights {base_weights}"
    description += _attach_adapters(model, adapters, adapter_file)
    _set_trainable(model, spec)
    if spec.gradient_checkpointing:
        _enable_gradient_checkpointing(model, spec)
    model_state(model).description = description
    return model


def build_model(recipe: RecipeConfig, device: Optional[torch.device] = None, *, pretrained: Optional[str] = None,
                base_weights: Optional[PathLike] = None, adapter_file: Optional[PathLike] = None) -> GeometryBackbone:
    """The recipe's backbone with its weights and adapters, frozen as the recipe says (:func:`build_backbone`).

    Args:
        recipe: a checked recipe; its ``data.size`` must fit the backbone's patch size.
        device: where to put it (default: where it was built, the CPU).
        pretrained, base_weights, adapter_file: as :func:`build_backbone`.
    """
    model = build_backbone(recipe.backbone, recipe.adapters, pretrained=pretrained, base_weights=base_weights,
                           adapter_file=adapter_file)
    check_input_size(recipe, getattr(model, "patch_size", None))
    return model if device is None else model.to(device)
