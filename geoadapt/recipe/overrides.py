"""Command-line overrides of a recipe: ``key.sub=value`` strings, each value typed by the schema field it sets."""

from __future__ import annotations

import copy
import typing
from typing import Any, Dict, List, Sequence

import yaml

from .schema import RecipeError, field_type

__all__ = ["apply_overrides"]


def _override_value(text: str, path: List[str]) -> Any:
    """The value of an override, typed by the schema field at ``path`` (YAML for everything not a string)."""
    tp = field_type(path)
    args = typing.get_args(tp)
    if tp is str or (typing.get_origin(tp) is typing.Union and set(args) == {str, type(None)}):
        if type(None) in args and text.lower() in ("null", "none", "~"):
            return None
        return text
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RecipeError(f"override {'.'.join(path)}={text!r}: the value is not valid YAML ({error})") from None


def apply_overrides(raw: Dict[str, Any], overrides: Sequence[str]) -> Dict[str, Any]:
    """A copy of ``raw`` with ``key.sub=value`` overrides applied (``adapters.lora.rank=8`` or ``adapters.0.rank``)."""
    result = copy.deepcopy(raw)
    for override in overrides:
        key, sep, text = override.partition("=")
        if not sep or not key:
            raise RecipeError(f"override {override!r} must have the form key.sub=value (e.g. train.lr=3.0e-4)")
        path = key.strip().split(".")
        node: Any = result
        for depth, part in enumerate(path[:-1]):
            if isinstance(node, list):  # the adapters list: by index or by adapter name
                node = _adapter_entry(node, part, ".".join(path[:depth + 1]))
                continue
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, (dict, list)):
                raise RecipeError(f"override {override!r}: {'.'.join(path[:depth + 1])} is {child!r}, not a section")
            node = child
        if isinstance(node, list):
            raise RecipeError(f"override {override!r}: name an adapter option, e.g. adapters.lora.rank=8")
        node[path[-1]] = _override_value(text, path)
    return result


def _adapter_entry(adapters: List[Any], part: str, place: str) -> Dict[str, Any]:
    """The options mapping of the adapter ``part`` names (an index or an adapter name) in the ``adapters:`` list."""
    names = [next(iter(entry)) if isinstance(entry, dict) and entry else entry for entry in adapters]
    index = int(part) if part.isdigit() else names.index(part) if part in names else None
    if index is None or index >= len(adapters):
        raise RecipeError(f"override {place}: no adapter {part!r} in this recipe; its adapters are "
                          f"{', '.join(map(str, names)) or '(none)'}")
    entry = adapters[index]
    if isinstance(entry, str):
        entry = adapters[index] = {entry: {}}
    name = next(iter(entry))
    if entry[name] is None:
        entry[name] = {}
    return entry[name]
