"""Finding and reading recipes: YAML files shipped in ``geoadapt.recipes`` or given by path."""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Dict, List, Union

import yaml

__all__ = ["recipe_dir", "list_recipes", "find_recipe", "read_recipe_yaml"]


def recipe_dir() -> Path:
    """The folder of the shipped recipes (``recipes/`` in the source tree, ``geoadapt/recipes`` once installed)."""
    from . import recipes

    return Path(recipes.__file__).parent


def list_recipes() -> List[str]:
    """Names of the shipped recipes."""
    return sorted(p.stem for p in recipe_dir().glob("*.yaml"))


def find_recipe(name_or_path: Union[str, Path]) -> Path:
    """The YAML file of a shipped recipe name, or an existing path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise FileNotFoundError(f"recipe file {path} does not exist")
        return path
    shipped = recipe_dir() / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    names = list_recipes()
    close = difflib.get_close_matches(str(name_or_path), names, n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise FileNotFoundError(f"unknown recipe {str(name_or_path)!r}.{hint} Shipped recipes: {', '.join(names)}; "
                            "or pass a path to a .yaml file")


def read_recipe_yaml(name_or_path: Union[str, Path]) -> Dict[str, Any]:
    """The raw mapping of a recipe file, read with ``yaml.safe_load``."""
    path = find_recipe(name_or_path)
    with open(path) as handle:
        content = yaml.safe_load(handle)
    if content is None:
        return {}
    if not isinstance(content, dict):
        raise ValueError(f"recipe {path} must be a mapping at top level, got {type(content).__name__}")
    return content
