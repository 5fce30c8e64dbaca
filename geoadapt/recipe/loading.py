"""Finding and loading recipes: YAML files shipped in ``geoadapt.recipes`` or given by path.

:func:`load_recipe` runs the whole pipeline: read the YAML (``yaml.safe_load``), merge its ``base:`` recipe (one
level), apply command-line overrides ``key.sub=value`` (:mod:`.overrides`), resolve ``${VARIABLE}`` references
from the environment, and check the result against the schema (:mod:`.schema`).
"""

from __future__ import annotations

import difflib
import os
import re
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import yaml

from .overrides import apply_overrides
from .schema import RecipeConfig, RecipeError, parse_recipe

__all__ = ["recipe_dir", "list_recipes", "find_recipe", "read_recipe_yaml", "load_recipe", "resolve_env"]


def recipe_dir() -> Path:
    """The folder of the shipped recipes (``recipes/`` in the source tree, ``geoadapt/recipes`` once installed)."""
    from .. import recipes

    return Path(recipes.__file__).parent


def list_recipes() -> List[str]:
    """Names of the shipped recipes."""
    return sorted(p.stem for p in recipe_dir().glob("*.yaml"))


def find_recipe(name_or_path: Union[str, Path], relative_to: Optional[Path] = None) -> Path:
    """The YAML file of a shipped recipe name, or an existing path (tried relative to ``relative_to`` first)."""
    path = Path(name_or_path)
    if relative_to is not None and not path.is_absolute() and (relative_to / path).is_file():
        return relative_to / path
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


def read_recipe_yaml(name_or_path: Union[str, Path], relative_to: Optional[Path] = None) -> Dict[str, Any]:
    """The raw mapping of a recipe file, read with ``yaml.safe_load`` (no ``base:`` merge, no checks)."""
    path = find_recipe(name_or_path, relative_to)
    with open(path) as handle:
        try:
            content = yaml.safe_load(handle)
        except yaml.YAMLError as error:
            raise RecipeError(f"recipe {path} is not valid YAML: {error}") from None
    if content is None:
        return {}
    if not isinstance(content, dict):
        raise RecipeError(f"recipe {path} must be a mapping at top level, got {type(content).__name__}")
    return content


def _merge(base: Dict[str, Any], child: Dict[str, Any]) -> Dict[str, Any]:
    """``child`` over ``base``: mappings merge key by key, everything else (lists included) is replaced."""
    merged = dict(base)
    for key, value in child.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _with_base(raw: Dict[str, Any], path: Path) -> Dict[str, Any]:
    """``raw`` merged over its ``base:`` recipe (looked up beside ``path`` first); one level of inheritance only."""
    if "base" not in raw:
        return raw
    child = dict(raw)
    base_name = child.pop("base")
    if not isinstance(base_name, str):
        raise RecipeError(f"recipe {path}: base must be a recipe name or path, got {base_name!r}")
    base = read_recipe_yaml(base_name, relative_to=path.parent)
    if "base" in base:
        raise RecipeError(f"recipe {path}: its base {base_name!r} has a base of its own ({base['base']!r}); "
                          "recipes inherit one level only")
    return _merge(base, child)


_ENV_REFERENCE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")


def resolve_env(raw: Any, environ: Mapping[str, str], unset: Dict[str, str], place: str = "") -> Any:
    """``raw`` with ``${VAR}`` / ``${VAR:-default}`` replaced from ``environ``.

    A value referring to an unset variable without default becomes None and is recorded in ``unset``
    (``{place: VAR}``): the recipe can still be read and inspected, and training refuses to start
    (:meth:`RecipeConfig.require_env`) with an error naming the variable and the key.
    """
    if isinstance(raw, dict):
        return {k: resolve_env(v, environ, unset, f"{place}.{k}" if place else str(k)) for k, v in raw.items()}
    if isinstance(raw, list):
        return [resolve_env(v, environ, unset, f"{place}[{i}]") for i, v in enumerate(raw)]
    if not isinstance(raw, str) or "${" not in raw:
        return raw
    missing = []

    def substitute(match: "re.Match[str]") -> str:
        name, default = match.group(1), match.group(2)
        if name in environ:
            return environ[name]
        if default is not None:
            return default
        missing.append(name)
        return ""

    value = _ENV_REFERENCE.sub(substitute, raw)
    if missing:
        unset[place] = missing[0]
        return None
    return value


def load_recipe(name_or_path: Union[str, Path], overrides: Sequence[str] = (),
                environ: Optional[Mapping[str, str]] = None) -> RecipeConfig:
    """Load, merge, override, resolve and check a recipe.

    Args:
        name_or_path: a shipped recipe (``"colonadapter"``, see :func:`list_recipes`) or a YAML file.
        overrides: ``"key.sub=value"`` strings, applied after the ``base:`` merge (``"train.lr=3.0e-4"``,
            ``"adapters.lora.rank=8"``, ``"data.root=/data/simcol"``); values are typed by the schema field.
        environ: where ``${VARIABLE}`` references are looked up (default ``os.environ``).

    Returns:
        the checked :class:`~geoadapt.recipe.schema.RecipeConfig`.

    Raises:
        RecipeError: an unknown key (naming its place and the close valid names), a wrong type or an
            out-of-range value; FileNotFoundError: an unknown recipe name.
    """
    path = find_recipe(name_or_path)
    raw = _with_base(read_recipe_yaml(path), path)
    raw = apply_overrides(raw, overrides)
    unset: Dict[str, str] = {}
    raw = resolve_env(raw, os.environ if environ is None else environ, unset)
    return parse_recipe(raw, name=path.stem, source=str(path), unset_env=unset)
