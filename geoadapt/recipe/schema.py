"""The recipe schema: config dataclasses for every section of a recipe, and the strict parser that fills them.

A recipe is a YAML mapping with the top-level sections ``backbone``, ``adapters``, ``objective``, ``data``,
``train`` and ``eval`` (see ``docs/reference/recipes.md`` for every key). :func:`parse_recipe` turns the mapping into a
:class:`RecipeConfig`, checking before anything is built that

- every key is known: an unknown key is an error naming the key, its place (``train.optimiser``) and the close
  valid names;
- every value has the field's type (YAML 1.1 reads ``1e-4`` as a string: float fields accept it) and lies in the
  field's range (``metadata["range"]``);
- cross-field rules hold (``__post_init__``).

Sections that configure a registered component (``objective``, ``data`` and each adapter) are flat: the keys
this schema does not own are the component's options, checked against the component's signature by
:func:`geoadapt.recipe.build.check_component_options` before the component is built.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Dict, List, Literal, Optional, Tuple, Union

__all__ = [
    "RecipeError",
    "BackboneConfig",
    "AdapterConfig",
    "ObjectiveConfig",
    "DataConfig",
    "ScheduleConfig",
    "StageConfig",
    "TrainConfig",
    "EvalConfig",
    "RecipeConfig",
    "parse_recipe",
    "schema_keys",
    "field_type",
    "SECTIONS",
]


class RecipeError(ValueError):
    """A recipe that does not fit the schema: the message names the key's place and what was expected."""


def _help(text: str, *, low: Optional[float] = None, high: Optional[float] = None, low_inclusive: bool = True,
          **extra: Any) -> Dict[str, Any]:
    """Field metadata: a help line and an optional range (``low``/``high``; ``low_inclusive=False`` for ``> low``)."""
    meta: Dict[str, Any] = {"help": text, **extra}
    if low is not None or high is not None:
        meta["range"] = (low, high, low_inclusive)
    return meta


# ----------------------------------------------------------------------------------------------- sections


@dataclass
class BackboneConfig:
    """``backbone:`` which registered backbone to build and what of it trains."""

    name: str = field(metadata=_help("registered backbone preset or family (`geoadapt list backbones`)"))
    pretrained: Optional[str] = field(default=None, metadata=_help(
        "local checkpoint file or folder, `bundled` for a preset that ships weights (dust3r_mini); null builds "
        "random weights (fine for tests and timing only)"))
    config: Dict[str, Any] = field(default_factory=dict, metadata=_help(
        "architecture keyword arguments passed to the factory (families only; presets fix them)"))
    freeze: bool = field(default=True, metadata=_help(
        "freeze every base weight once the adapters are attached (adapters train, the base does not)"))
    trainable: List[str] = field(default_factory=list, metadata=_help(
        "shell-style patterns of base parameter names that train even when `freeze` is true (e.g. `head*`)"))
    gradient_checkpointing: bool = field(default=False, metadata=_help(
        "recompute block activations in the backward pass (the backbone must define "
        "`set_gradient_checkpointing(enabled)`)"))


@dataclass
class AdapterConfig:
    """One entry of ``adapters:`` (a single-key mapping ``- lora: {rank: 16, ...}``), attached in list order."""

    name: str = field(metadata=_help("registered adapter (`geoadapt list adapters`)"))
    options: Dict[str, Any] = field(default_factory=dict, metadata=_help(
        "keyword arguments of the adapter's attach function"))


@dataclass
class ObjectiveConfig:
    """``objective:`` the registered objective and its weights (every other key is passed to its constructor)."""

    name: str = field(metadata=_help("registered objective (`geoadapt list objectives`)"))
    options: Dict[str, Any] = field(default_factory=dict, metadata=_help(
        "the objective's keyword arguments (loss weights etc.), written flat beside `name`"))


@dataclass
class DataConfig:
    """``data:`` the registered data set; every key not listed here is an option of the data set's ``open``."""

    name: str = field(metadata=_help("registered data set (`geoadapt list datasets`)"))
    root: Optional[str] = field(default=None, metadata=_help(
        "the data set's folder; usually `${ENV_VAR}` or given on the command line (`data.root=PATH`)"))
    split: Union[str, List[str]] = field(default="train", metadata=_help(
        "the split trained on: a split name of the data set or a list of sequence names"))
    val_split: Union[None, str, List[str]] = field(default=None, metadata=_help(
        "held-out split (name or list of sequences) for the validation pass; null disables validation"))
    num_workers: int = field(default=0, metadata=_help(
        "DataLoader worker processes (exact resume is guaranteed with 0)", low=0))
    options: Dict[str, Any] = field(default_factory=dict, metadata=_help(
        "options of the data set (image_size, strides, ...), written flat beside `name`"))


@dataclass
class ScheduleConfig:
    """``train.schedule:`` the learning-rate schedule, stepped with every optimiser step of its phase."""

    name: Literal["constant", "step", "cosine"] = field(default="constant", metadata=_help(
        "constant, step (multiply by `gamma` every `step_size` units) or cosine (to `min_lr_ratio`)"))
    step_size: float = field(default=1.0, metadata=_help(
        "for `step`: the interval, in `unit`s", low=0.0, low_inclusive=False))
    unit: Literal["epoch", "step"] = field(default="epoch", metadata=_help("unit of `step_size`: epoch or step"))
    gamma: float = field(default=0.5, metadata=_help("for `step`: the factor", low=0.0, high=1.0,
                                                     low_inclusive=False))
    min_lr_ratio: float = field(default=0.0, metadata=_help("for `cosine`: final lr / initial lr", low=0.0,
                                                            high=1.0))
    warmup_steps: int = field(default=0, metadata=_help("linear lr warm-up from 0, in optimiser steps", low=0))


@dataclass
class StageConfig:
    """``train.warmup_stage:`` steps run before the main training with only some phases (the flow-net warm-up)."""

    phases: List[str] = field(default_factory=list, metadata=_help(
        "the objective phases the stage runs (ColonAdapter: [flow])"))
    steps: Optional[int] = field(default=None, metadata=_help("length in steps", low=0))
    epochs: Optional[float] = field(default=None, metadata=_help("length in epochs (instead of steps)", low=0.0))

    def __post_init__(self) -> None:
        if self.steps is not None and self.epochs is not None:
            raise ValueError("give either steps or epochs, not both")


@dataclass
class TrainConfig:
    """``train:`` optimisation, schedule, length, precision, checkpointing and seed."""

    optimizer: Literal["adam", "adamw", "sgd"] = field(default="adam", metadata=_help(
        "one optimiser of this kind per objective phase"))
    lr: float = field(default=1.0e-4, metadata=_help("learning rate of every phase", low=0.0, low_inclusive=False))
    phase_lr: Dict[str, float] = field(default_factory=dict, metadata=_help(
        "learning rate per phase, overriding `lr` (e.g. {flow: 1.0e-4})"))
    weight_decay: float = field(default=0.0, metadata=_help("weight decay", low=0.0))
    betas: Tuple[float, float] = field(default=(0.9, 0.999), metadata=_help("Adam betas"))
    momentum: float = field(default=0.9, metadata=_help("for sgd", low=0.0, high=1.0))
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig, metadata=_help("learning-rate schedule"))
    epochs: Optional[float] = field(default=None, metadata=_help(
        "training length in epochs of the training split", low=0.0, low_inclusive=False))
    steps: Optional[int] = field(default=None, metadata=_help(
        "training length in optimiser steps (instead of epochs)", low=1))
    batch_size: int = field(default=8, metadata=_help("samples per process and micro-batch", low=1))
    accumulation: int = field(default=1, metadata=_help("micro-batches accumulated per optimiser step", low=1))
    precision: Literal["auto", "fp32", "bf16", "fp16"] = field(default="auto", metadata=_help(
        "autocast dtype; fp16 uses a gradient scaler; auto: bf16 on GPUs that support it, fp16 on older GPUs, "
        "fp32 on the CPU"))
    grad_clip: Optional[float] = field(default=None, metadata=_help(
        "clip each phase's gradient norm to this; null: no clipping", low=0.0, low_inclusive=False))
    max_bad_steps: int = field(default=10, metadata=_help(
        "abort after this many steps skipped for a NaN/inf loss or gradient", low=0))
    phases: Optional[List[str]] = field(default=None, metadata=_help(
        "the objective phases run at every step; null: all of the objective's phases"))
    warmup_stage: Optional[StageConfig] = field(default=None, metadata=_help(
        "a stage before the main training that runs only some phases (the flow-net warm-up)"))
    checkpoint_every: int = field(default=500, metadata=_help("steps between checkpoints", low=1))
    log_every: int = field(default=10, metadata=_help("steps between TensorBoard scalar writes", low=1))
    val_every: int = field(default=0, metadata=_help("steps between validation passes; 0: at the end only",
                                                     low=0))
    seed: int = field(default=0, metadata=_help("seed of torch, numpy, python and the data order"))
    device: str = field(default="auto", metadata=_help("auto (CUDA when present), cpu, cuda or cuda:N"))

    def __post_init__(self) -> None:
        if (self.epochs is None) == (self.steps is None):
            raise ValueError("give exactly one of train.epochs and train.steps")
        for phase, lr in self.phase_lr.items():
            if not 0 < lr < math.inf:
                raise ValueError(f"phase_lr.{phase} must be a finite number > 0, got {lr}")


@dataclass
class EvalConfig:
    """``eval:`` the protocol for `geoadapt eval` and the validation pass during training."""

    protocol: str = field(default="depth", metadata=_help(
        "evaluation protocol: a registered one (`geoadapt list protocols`) or all (validation during training "
        "always reports depth metrics)"))
    max_depth: Optional[float] = field(default=None, metadata=_help(
        "depth cap in the data set's units; null: the data set's own cap", low=0.0, low_inclusive=False))
    val_batches: int = field(default=4, metadata=_help("batches of the held-out split per validation pass",
                                                       low=1))
    image_batch: int = field(default=4, metadata=_help(
        "predicted-depth images written to TensorBoard per validation pass (from a fixed batch)", low=0))


@dataclass
class RecipeConfig:
    """A whole recipe. ``name`` and ``source`` record where it came from; they are not YAML keys."""

    backbone: BackboneConfig
    objective: ObjectiveConfig
    data: DataConfig
    train: TrainConfig
    adapters: List[AdapterConfig] = field(default_factory=list)
    eval: EvalConfig = field(default_factory=EvalConfig)
    name: str = "recipe"
    source: Optional[str] = None
    # {place: VARIABLE} for ${VARIABLE} references whose variable was unset when loading.
    unset_env: Dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> Dict[str, Any]:
        """The recipe as a plain YAML-ready mapping (flat component options, as written in files)."""
        return {
            "backbone": _to_plain(self.backbone),
            "adapters": [{adapter.name: dict(adapter.options)} for adapter in self.adapters],
            "objective": {"name": self.objective.name, **self.objective.options},
            "data": {**{k: v for k, v in _to_plain(self.data).items() if k != "options"}, **self.data.options},
            "train": _to_plain(self.train),
            "eval": _to_plain(self.eval),
        }

    def require_env(self) -> None:
        """Raise RecipeError naming every ``${VARIABLE}`` the recipe needs but the environment lacks."""
        if self.unset_env:
            needed = [f"{place}: ${{{variable}}} (or pass {place}=VALUE)"
                      for place, variable in sorted(self.unset_env.items())]
            raise RecipeError(f"recipe {self.name!r} needs environment variables that are not set: "
                              + "; ".join(needed))


SECTIONS: Dict[str, Any] = {
    "backbone": BackboneConfig,
    "adapters": AdapterConfig,
    "objective": ObjectiveConfig,
    "data": DataConfig,
    "train": TrainConfig,
    "eval": EvalConfig,
}
"""Top-level keys and their section dataclasses (``adapters`` is a list of AdapterConfig)."""

# Sections whose unknown keys are the component's options rather than errors.
_FLAT_OPTIONS = {ObjectiveConfig: "options", DataConfig: "options"}


def _to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [_to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    return value


# ----------------------------------------------------------------------------------------------- parsing


def _unknown_key(key: Any, place: str, valid: List[str]) -> RecipeError:
    close = difflib.get_close_matches(str(key), valid, n=3, cutoff=0.6)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return RecipeError(f"unknown recipe key {place}.{key}.{hint} Valid keys of {place}: {', '.join(valid)}"
                       if place else f"unknown recipe key {key!r}.{hint} Valid top-level keys: {', '.join(valid)}")


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is typing.Union:
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin in (list, tuple, dict):
        return {list: "a list", tuple: "a list", dict: "a mapping"}[origin]
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {type(None): "null", bool: "true/false", int: "an integer", float: "a number", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp)))


def _coerce(value: Any, tp: Any, place: str) -> Any:
    """``value`` converted to the annotation ``tp``, or a RecipeError naming ``place``."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        return parse_section(tp, value, place)
    coerce = _BY_ORIGIN.get(origin) or _SCALARS.get(tp)
    return value if coerce is None else coerce(value, tp, place)


def _coerce_union(value: Any, tp: Any, place: str) -> Any:
    """The first member of ``Optional[...]`` / ``Union[...]`` that takes ``value``."""
    args = typing.get_args(tp)
    if value is None and type(None) in args:
        return None
    errors = []
    for candidate in [a for a in args if a is not type(None)]:
        try:
            return _coerce(value, candidate, place)
        except RecipeError as error:
            errors.append(error)
    if len(errors) == 1:
        raise errors[0]
    raise RecipeError(f"recipe key {place} must be {_type_name(tp)}, got {value!r}")


def _coerce_literal(value: Any, tp: Any, place: str) -> Any:
    """``value`` if it is one of the ``Literal``'s choices (the error names the close ones)."""
    args = typing.get_args(tp)
    if value not in args:
        close = difflib.get_close_matches(str(value), [str(a) for a in args], n=2, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise RecipeError(f"recipe key {place} must be {_type_name(tp)}; got {value!r}.{hint}")
    return value


def _coerce_sequence(value: Any, tp: Any, place: str) -> Any:
    """A list (``List[X]``) or tuple (``Tuple[X, ...]`` or a fixed ``Tuple[X, Y]``) with each item coerced."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if not isinstance(value, (list, tuple)):
        raise RecipeError(f"recipe key {place} must be a list, got {value!r}")
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            raise RecipeError(f"recipe key {place} must be a list of {len(args)} values, got {value!r}")
        return tuple(_coerce(v, a, f"{place}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    item = args[0] if args else Any
    items = [_coerce(v, item, f"{place}[{i}]") for i, v in enumerate(value)]
    return tuple(items) if origin is tuple else items


def _coerce_mapping(value: Any, tp: Any, place: str) -> Dict[str, Any]:
    """A mapping with string keys and each value coerced to ``Dict[str, X]``'s X."""
    if not isinstance(value, dict):
        raise RecipeError(f"recipe key {place} must be a mapping, got {value!r}")
    args = typing.get_args(tp)
    item = args[1] if args else Any
    return {str(k): _coerce(v, item, f"{place}.{k}") for k, v in value.items()}


def _coerce_bool(value: Any, tp: Any, place: str) -> bool:
    """Only true / false (YAML's), never 0 / 1 or strings."""
    if not isinstance(value, bool):
        raise RecipeError(f"recipe key {place} must be true or false, got {value!r}")
    return value


def _coerce_int(value: Any, tp: Any, place: str) -> int:
    """An integer, or a float with no fractional part (``1e3``); never a bool."""
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise RecipeError(f"recipe key {place} must be an integer, got {value!r}")
    return value


def _coerce_float(value: Any, tp: Any, place: str) -> float:
    """A number; YAML 1.1 reads ``1e-4`` (no dot) as a string, so a string that parses as a float is one."""
    if not isinstance(value, bool) and isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    raise RecipeError(f"recipe key {place} must be a number, got {value!r}")


def _coerce_str(value: Any, tp: Any, place: str) -> str:
    """A string, never a number YAML read from an unquoted value."""
    if not isinstance(value, str):
        raise RecipeError(f"recipe key {place} must be a string, got {value!r}")
    return value


_BY_ORIGIN = {typing.Union: _coerce_union, Literal: _coerce_literal, list: _coerce_sequence,
              tuple: _coerce_sequence, dict: _coerce_mapping}
_SCALARS = {bool: _coerce_bool, int: _coerce_int, float: _coerce_float, str: _coerce_str}


def _check_range(value: Any, meta: Dict[str, Any], place: str) -> None:
    if "range" not in meta or value is None:
        return
    low, high, low_inclusive = meta["range"]
    if not math.isfinite(value):  # NaN fails every comparison below, and inf is no setting anywhere
        raise RecipeError(f"recipe key {place} must be a finite number, got {value}")
    too_low = low is not None and (value < low if low_inclusive else value <= low)
    too_high = high is not None and value > high
    if too_low or too_high:
        left = "[" if low_inclusive else "("
        interval = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise RecipeError(f"recipe key {place} must be in {interval}, got {value}")


def parse_section(cls: Any, raw: Any, place: str) -> Any:
    """Fill the dataclass ``cls`` from the mapping ``raw`` found at ``place`` (e.g. ``"train"``)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise RecipeError(f"recipe key {place} must be a mapping, got {raw!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    options_field = _FLAT_OPTIONS.get(cls)
    own = [name for name in fields if name != options_field]
    values: Dict[str, Any] = {}
    options: Dict[str, Any] = {}
    for key, value in raw.items():
        if key in own:
            sub_place = f"{place}.{key}"
            values[key] = _coerce(value, hints[key], sub_place)
            _check_range(values[key], fields[key].metadata, sub_place)
        elif options_field is not None:
            options[str(key)] = value
        else:
            raise _unknown_key(key, place, own)
    missing = [name for name in own if name not in values and fields[name].default is dataclasses.MISSING
               and fields[name].default_factory is dataclasses.MISSING]
    if missing:
        raise RecipeError(f"recipe key {place}.{missing[0]} is required ({fields[missing[0]].metadata.get('help')})")
    if options_field is not None:
        values[options_field] = options
    try:
        return cls(**values)
    except (ValueError, TypeError) as error:
        raise RecipeError(f"recipe section {place}: {error}") from None


def _parse_adapters(raw: Any) -> List[AdapterConfig]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise RecipeError(f"recipe key adapters must be a list of single-key mappings (- lora: {{rank: 16}}), "
                          f"got {raw!r}")
    adapters = []
    for index, entry in enumerate(raw):
        if isinstance(entry, str):
            entry = {entry: {}}
        if not isinstance(entry, dict) or len(entry) != 1:
            raise RecipeError(f"recipe key adapters[{index}] must be a single-key mapping such as "
                              f"`- lora: {{rank: 16}}`, got {entry!r}")
        (name, options), = entry.items()
        if options is None:
            options = {}
        if not isinstance(options, dict):
            raise RecipeError(f"recipe key adapters[{index}].{name} must be a mapping of options, got {options!r}")
        adapters.append(AdapterConfig(name=str(name), options=dict(options)))
    return adapters


def parse_recipe(raw: Dict[str, Any], *, name: str = "recipe", source: Optional[str] = None,
                 unset_env: Optional[Dict[str, str]] = None) -> RecipeConfig:
    """Check the resolved mapping ``raw`` against the schema and return the :class:`RecipeConfig`."""
    if not isinstance(raw, dict):
        raise RecipeError(f"a recipe must be a mapping at top level, got {type(raw).__name__}")
    for key in raw:
        if key not in SECTIONS:
            raise _unknown_key(key, "", list(SECTIONS))
    for required in ("backbone", "objective", "data", "train"):
        if required not in raw:
            raise RecipeError(f"recipe {name!r} lacks the required section {required!r}")
    return RecipeConfig(
        backbone=parse_section(BackboneConfig, raw["backbone"], "backbone"),
        adapters=_parse_adapters(raw.get("adapters")),
        objective=parse_section(ObjectiveConfig, raw["objective"], "objective"),
        data=parse_section(DataConfig, raw["data"], "data"),
        train=parse_section(TrainConfig, raw["train"], "train"),
        eval=parse_section(EvalConfig, raw.get("eval"), "eval"),
        name=name,
        source=source,
        unset_env=dict(unset_env or {}),
    )


def field_type(path: List[str]) -> Any:
    """The annotation of the schema field at ``path`` (``["train", "lr"]``), or Any where the schema is open."""
    if not path or path[0] not in SECTIONS or path[0] == "adapters":
        return Any
    cls: Any = SECTIONS[path[0]]
    tp: Any = cls
    for key in path[1:]:
        while typing.get_origin(tp) is typing.Union:  # Optional[StageConfig] -> StageConfig
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        if not dataclasses.is_dataclass(tp):
            return Any
        hints = typing.get_type_hints(tp)
        if key not in hints or key == _FLAT_OPTIONS.get(tp):
            return Any
        tp = hints[key]
    return tp


def schema_keys() -> List[Tuple[str, str, str, str]]:
    """``(place, type, default, help)`` of every schema key, for the reference in ``docs/reference/recipes.md``."""
    rows: List[Tuple[str, str, str, str]] = []

    def walk(cls: Any, prefix: str) -> None:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name == _FLAT_OPTIONS.get(cls) or (cls is AdapterConfig):
                continue
            tp = hints[f.name]
            if f.default is not dataclasses.MISSING:
                default = repr(f.default)
            elif f.default_factory is not dataclasses.MISSING:
                made = f.default_factory()
                default = "(section)" if dataclasses.is_dataclass(made) else repr(made)
            else:
                default = "required"
            rows.append((f"{prefix}.{f.name}", _type_name(tp), default, f.metadata.get("help", "")))
            inner = tp
            if typing.get_origin(inner) is typing.Union:
                inner = next(a for a in typing.get_args(inner) if a is not type(None))
            if dataclasses.is_dataclass(inner):
                walk(inner, f"{prefix}.{f.name}")

    for section, cls in SECTIONS.items():
        if section != "adapters":
            walk(cls, section)
    return rows
