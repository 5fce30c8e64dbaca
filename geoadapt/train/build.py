"""Building the parts of a training run from a :class:`~geoadapt.train.config.RecipeConfig`, through the registries.

The trainer opens the data first (cheap, and it checks the files), then builds the model
(:func:`geoadapt.run.build_model`, the one recipe -> model path) and the objective.
:func:`check_components` validates every component name and option before any of them is built.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import logging
import typing
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Set, Union

import torch
from torch import nn

from ..registry import ADAPTERS, BACKBONES, DATASETS, OBJECTIVES
from .config import RecipeConfig, RecipeError

__all__ = ["check_component_options", "check_components", "check_input_size", "build_objective", "build_dataset",
           "ParameterReport", "parameter_report", "phase_parameters"]

logger = logging.getLogger(__name__)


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
    return OBJECTIVES.get(name)


def check_components(recipe: RecipeConfig) -> None:
    """Every registry name exists and every component option is accepted; raises RecipeError otherwise."""
    try:
        BACKBONES.get(recipe.backbone.name)
        adapters = [ADAPTERS.get(adapter.name) for adapter in recipe.adapters]
        objective = _objective_class(recipe.objective.name)
        dataset = DATASETS.get(recipe.data.name)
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


def phase_parameters(objective: nn.Module, model: nn.Module, phases: Sequence[str]) -> Dict[str, List[nn.Parameter]]:
    """The trainable parameters of each phase, from ``objective.parameter_groups(model)``.

    Frozen parameters are dropped; a parameter in two phases, a phase the objective does not know, or a
    trainable model parameter that no phase optimises is an error (it would silently never train).
    """
    groups = objective.parameter_groups(model)
    unknown = [p for p in phases if p not in groups]
    if unknown:
        raise ValueError(f"objective.parameter_groups has no group for phase(s) {unknown}; it has {list(groups)}")
    owner: Dict[int, str] = {}
    result: Dict[str, List[nn.Parameter]] = {}
    for phase in objective.phases:
        kept = []
        for parameter in groups.get(phase, []):
            if not parameter.requires_grad or id(parameter) in owner and owner[id(parameter)] == phase:
                continue
            if id(parameter) in owner:
                raise ValueError(f"a parameter is in the groups of both phase {owner[id(parameter)]!r} and {phase!r}")
            owner[id(parameter)] = phase
            kept.append(parameter)
        result[phase] = kept
    orphans = [name for name, p in model.named_parameters() if p.requires_grad and id(p) not in owner]
    if orphans:
        raise ValueError(f"{len(orphans)} trainable model parameters are in no phase of the objective, e.g. "
                         f"{orphans[:3]}; freeze them in the recipe or fix the objective's parameter_groups")
    return result


@dataclass
class ParameterReport:
    """Parameter counts at the start of training."""

    base_trainable: int
    base_frozen: int
    adapter_trainable: int
    adapter_frozen: int
    objective_trainable: int

    def __str__(self) -> str:
        total = self.base_trainable + self.base_frozen + self.adapter_trainable + self.adapter_frozen
        return (f"parameters: backbone {self.base_trainable:,} trainable / {self.base_frozen:,} frozen; "
                f"adapters {self.adapter_trainable:,} trainable / {self.adapter_frozen:,} frozen "
                f"(model total {total:,}); objective nets {self.objective_trainable:,} trainable")


def parameter_report(model: nn.Module, objective: nn.Module) -> ParameterReport:
    base: Set[int] = getattr(model, "base_parameter_ids", set())
    counts = {"base_trainable": 0, "base_frozen": 0, "adapter_trainable": 0, "adapter_frozen": 0}
    for parameter in model.parameters():
        kind = "base" if id(parameter) in base else "adapter"
        counts[f"{kind}_{'trainable' if parameter.requires_grad else 'frozen'}"] += parameter.numel()
    model_ids = {id(p) for p in model.parameters()}
    objective_trainable = sum(p.numel() for p in objective.parameters() if p.requires_grad and id(p) not in model_ids)
    return ParameterReport(objective_trainable=objective_trainable, **counts)
