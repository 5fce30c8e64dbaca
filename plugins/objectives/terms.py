"""Objectives built from registered terms by recipe: each term a weighted, named entry of ``OBJECTIVE_TERMS``.

A recipe lists terms as ``{name: {weight: w, option: value, ...}}`` over the objective's defaults: an entry
overrides the default's weight and options, ``null`` drops the term, a new name adds that registered term.
"""

from __future__ import annotations

import inspect
import numbers
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Tuple

import torch

from geoadapt.checks import check_choice
from geoadapt.plugins.losses.common import Terms
from geoadapt.registry import OBJECTIVE_TERMS, UnknownNameError

__all__ = ["TermSpec", "resolve_terms", "weighted_sum"]


@dataclass(frozen=True)
class TermSpec:
    """One term of an objective: its weight in the loss and the keyword options its function is called with."""

    weight: float
    options: Dict[str, Any] = field(default_factory=dict)


def _check_options(name: str, options: Mapping[str, Any], place: str) -> None:
    """Raise ValueError for an option the term's function does not take, naming the valid ones."""
    parameters = list(inspect.signature(OBJECTIVE_TERMS.get(name)).parameters.values())[1:]
    valid = [p.name for p in parameters if p.kind is inspect.Parameter.KEYWORD_ONLY]
    for key in options:
        check_choice(key, f"an option of {place}.{name}", ["weight", *valid])


def _spec(name: str, entry: Mapping[str, Any], place: str) -> TermSpec:
    if not isinstance(entry, Mapping):
        raise ValueError(f"{place}.{name} must be a mapping such as {{weight: 0.1}} or null, got {entry!r}")
    options = dict(entry)
    if "weight" not in options:
        raise ValueError(f"{place}.{name} needs a weight (a term the objective does not have by default)")
    weight = options.pop("weight")
    if isinstance(weight, bool) or not isinstance(weight, numbers.Real) or not weight >= 0:
        raise ValueError(f"{place}.{name}.weight must be a number >= 0, got {weight!r}")
    _check_options(name, options, place)
    return TermSpec(float(weight), options)


def resolve_terms(defaults: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, Optional[Mapping[str, Any]]],
                  place: str = "terms") -> Dict[str, TermSpec]:
    """The terms to sum: ``defaults`` (``{name: {weight, options}}``) with ``overrides`` laid over them by name.

    Raises ValueError naming ``place`` for an unregistered term, a missing or negative weight, or an option the
    term's function does not take.
    """
    merged: Dict[str, Optional[Dict[str, Any]]] = {name: dict(entry) for name, entry in defaults.items()}
    for name, entry in overrides.items():
        try:
            OBJECTIVE_TERMS.get(name)
        except UnknownNameError as error:
            raise ValueError(f"{place}: {error}") from None
        merged[name] = None if entry is None else {**(merged.get(name) or {}), **entry}
    specs = {name: _spec(name, entry, place) for name, entry in merged.items() if entry is not None}
    if not specs:
        raise ValueError(f"{place} drops every term of the objective; keep at least one")
    return specs


def weighted_sum(terms: Mapping[str, TermSpec], inputs: Any) -> Tuple[torch.Tensor, Terms]:
    """``sum_i weight_i * term_i(inputs, **options_i)`` and the logged values: each term's under its name, plus
    what the terms log besides (detached)."""
    loss: Any = 0.0
    logged: Terms = {}
    for name, spec in terms.items():
        value, extra = OBJECTIVE_TERMS.get(name)(inputs, **spec.options)
        loss = loss + spec.weight * value
        logged.update({name: value.detach(), **extra})
    return loss, logged
