"""The adapter contract: the record an adapter registers, attaching one, and which tensors are adapters'.

An adapter registers one :class:`AdapterSpec` in ``ADAPTERS`` with :func:`register_adapter` (as peft's
``register_peft_method``): its name, config dataclass, install function, the prefix of its tensors' key parts and
the hooks where it differs from the generic code. :func:`install_adapter` is the one way an adapter goes onto a
model: it refuses a second attach, installs, records the adapter in :func:`~geoadapt.model_state.model_state` and
leaves exactly the adapter parameters trainable. The key prefixes of the attached adapters alone decide what
trains and what an adapter file holds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional

import torch
from torch import nn

from .backbone_base import GeometryBackbone
from .model_state import AttachedAdapter, model_state
from .registry import ADAPTERS

__all__ = ["AdapterSpec", "register_adapter", "adapter_spec", "install_adapter", "attached_specs",
           "check_backbone", "is_adapter_key", "mark_only_adapters_trainable", "adapter_state_dict",
           "base_state_dict"]


@dataclass(frozen=True)
class AdapterSpec:
    """What registering an adapter gives the generic code.

    Attributes:
        name: the registered name (recipe ``adapters:`` entries, adapter-file records).
        config_class: its config dataclass; adapter files record its fields.
        install: ``install(model, config) -> placement``: attaches the adapter in place and returns a JSON-able
            dict of where it went (recorded beside the config); :func:`install_adapter` does the rest.
        attach: the user-facing ``attach(model, **options) -> model`` that recipes call.
        key_prefix: the adapter's state-dict keys are those with a dot-separated part starting with it
            (LoRA: ``lora_``, peft's prefix; the DRM: ``drm``, its sub-module).
        config_from_record: builds the config to re-attach from a file's record; default: the config class from
            the record's entries that are its fields.
        merge: ``merge(model)`` folds the adapter into the base weights; None: it cannot be merged and stays.
        save_peft: ``save_peft(model, folder)`` writes the adapter as peft saves it; None: it has no peft form.
    """

    name: str
    config_class: type
    install: Callable[[GeometryBackbone, Any], Dict[str, Any]]
    attach: Callable[..., GeometryBackbone]
    key_prefix: str
    config_from_record: Optional[Callable[[Mapping[str, Any]], Any]] = None
    merge: Optional[Callable[[GeometryBackbone], None]] = None
    save_peft: Optional[Callable[[GeometryBackbone, Path], None]] = None

    def owns_key(self, key: str) -> bool:
        """Whether the state-dict key (or module name) ``key`` belongs to this adapter."""
        return any(part.startswith(self.key_prefix) for part in key.split("."))

    def config_of(self, record: Mapping[str, Any]) -> Any:
        """The config to re-attach the adapter an adapter file records as ``record``."""
        if self.config_from_record is not None:
            return self.config_from_record(record)
        names = {f.name for f in dataclasses.fields(self.config_class)}
        return self.config_class(**{key: value for key, value in record.items() if key in names})


def register_adapter(name: str, *, override: bool = False, **record: Any) -> AdapterSpec:
    """Register the adapter ``name`` in ``ADAPTERS`` (the keyword arguments are the fields of :class:`AdapterSpec`)."""
    spec = AdapterSpec(name=name, **record)
    if not dataclasses.is_dataclass(spec.config_class):
        raise TypeError(f"adapter {name!r}: config_class must be a dataclass, got {spec.config_class!r}")
    if not spec.key_prefix:
        raise ValueError(f"adapter {name!r}: key_prefix must name the start of its tensors' key parts")
    ADAPTERS.add(name, spec, override=override)
    return spec


def adapter_spec(name: str) -> AdapterSpec:
    """The record of the registered adapter ``name``; an unknown name lists the valid ones."""
    spec = ADAPTERS.get(name)
    if not isinstance(spec, AdapterSpec):
        raise TypeError(f"adapter {name!r} is registered as {spec!r}, not as a record: register adapters with "
                        "geoadapt.adapters.register_adapter (docs/how-to/add-an-adapter.md)")
    return spec


def check_backbone(model: object, function: str) -> None:
    """Raise TypeError unless ``model`` is a geoadapt backbone (adapters rely on its injection contract)."""
    if not isinstance(model, GeometryBackbone):
        raise TypeError(f"{function} expects a geoadapt GeometryBackbone (from geoadapt.create_backbone), "
                        f"got {type(model).__name__}")


def install_adapter(model: GeometryBackbone, name: str, config: Any) -> GeometryBackbone:
    """Attach the registered adapter ``name`` with ``config`` to ``model`` in place, record it, and return ``model``.

    Raises:
        ValueError: an adapter of that name is attached already.
    """
    check_backbone(model, f"attaching adapter {name!r}")
    spec = adapter_spec(name)
    state = model_state(model)
    if name in state.adapters:
        raise ValueError(f"a {name!r} adapter is attached to this {type(model).__name__} already (config "
                         f"{state.adapters[name].config}); attach each adapter once, to a fresh model")
    placement = spec.install(model, config)
    state.adapters[name] = AttachedAdapter(config=config, placement=dict(placement or {}))
    mark_only_adapters_trainable(model)
    return model


def attached_specs(model: nn.Module) -> List[AdapterSpec]:
    """The records of the adapters attached to ``model``, in attach order."""
    return [adapter_spec(name) for name in model_state(model).adapters]


def is_adapter_key(model: nn.Module, key: str) -> bool:
    """Whether the state-dict key or module name ``key`` of ``model`` belongs to one of its attached adapters."""
    return any(spec.owns_key(key) for spec in attached_specs(model))


def mark_only_adapters_trainable(model: nn.Module) -> None:
    """Adapter parameters require grad, every other parameter of ``model`` does not."""
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(is_adapter_key(model, name))


def adapter_state_dict(model: nn.Module) -> Dict[str, torch.Tensor]:
    """The entries of ``model.state_dict()`` that belong to its attached adapters."""
    return {key: value for key, value in model.state_dict().items() if is_adapter_key(model, key)}


def base_state_dict(model: nn.Module) -> Dict[str, torch.Tensor]:
    """The entries of ``model.state_dict()`` that are the backbone's own, under its checkpoint names.

    peft keeps a wrapped layer's weight as ``<name>.base_layer.weight``; that component is dropped, so the keys
    are the ones a fresh backbone (and its official checkpoint) has, whether LoRA is attached or not.
    """
    return {key.replace(".base_layer.", "."): value for key, value in model.state_dict().items()
            if not is_adapter_key(model, key)}
