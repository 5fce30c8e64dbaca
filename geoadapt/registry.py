"""One small registry type, with an instance per kind of component.

Built-ins register themselves with a decorator when ``geoadapt`` is imported; third-party packages add
entries through the entry-point group ``geoadapt.plugins`` (each entry point names a module, or a callable
taking no argument, that registers its components when loaded).

Example:
    >>> from geoadapt.registry import BACKBONES
    >>> @BACKBONES.register("my_model")
    ... def build_my_model(pretrained=None, **config): ...
"""

from __future__ import annotations

import difflib
import fnmatch
import logging
from typing import Any, Callable, Dict, Generic, Iterator, List, Optional, TypeVar

__all__ = [
    "Registry",
    "UnknownNameError",
    "BACKBONES",
    "ADAPTERS",
    "LOSSES",
    "OBJECTIVES",
    "OBJECTIVE_TERMS",
    "NETWORKS",
    "DATASETS",
    "PROTOCOLS",
    "load_entry_point_plugins",
]

logger = logging.getLogger(__name__)

T = TypeVar("T")

ENTRY_POINT_GROUP = "geoadapt.plugins"


class UnknownNameError(KeyError, ValueError):
    """A name that is not in a registry. Subclasses KeyError and ValueError so either can be caught."""

    def __str__(self) -> str:  # KeyError would otherwise print the message quoted
        return str(self.args[0])


class Registry(Generic[T]):
    """A named collection of components of one kind (backbones, adapters, losses, ...).

    Args:
        kind: what the entries are, used in error messages ("backbone", "loss", ...).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: Dict[str, T] = {}

    def register(self, name: Optional[str] = None, *, override: bool = False) -> Callable[[T], T]:
        """Decorator registering ``obj`` under ``name`` (default: its ``__name__``); returns it unchanged."""

        def decorator(obj: T) -> T:
            self.add(name or getattr(obj, "__name__"), obj, override=override)
            return obj

        return decorator

    def add(self, name: str, obj: T, *, override: bool = False) -> None:
        """Register ``obj`` under ``name``. Registering a taken name is an error unless ``override``."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.kind} names must be non-empty strings, got {name!r}")
        if name in self._entries and not override and self._entries[name] is not obj:
            raise ValueError(f"a {self.kind} named {name!r} is already registered ({self._entries[name]!r}); "
                             "pass override=True to replace it")
        self._entries[name] = obj

    def remove(self, name: str) -> T:
        """Take ``name`` out and return its entry (a test's temporary member); an unknown name raises
        UnknownNameError."""
        self.get(name)
        return self._entries.pop(name)

    def get(self, name: str) -> T:
        """The entry called ``name``; an unknown name raises UnknownNameError listing close and valid names."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise UnknownNameError(self._unknown_message(name)) from None

    def _unknown_message(self, name: Any) -> str:
        valid = self.names()
        close = difflib.get_close_matches(str(name), valid, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        return f"unknown {self.kind} {name!r}.{hint} Valid {self.kind} names: {', '.join(valid) or '(none)'}"

    def names(self, pattern: Optional[str] = None) -> List[str]:
        """Sorted registered names, optionally filtered by a shell-style pattern (``"dust3r_*"``)."""
        names = sorted(self._entries)
        return [n for n in names if fnmatch.fnmatch(n, pattern)] if pattern else names

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {len(self)} entries)"


BACKBONES: Registry[Callable[..., Any]] = Registry("backbone")
"""Factories ``fn(pretrained=None, **config) -> GeometryBackbone``, one per preset and one per family."""

ADAPTERS: Registry[Callable[..., Any]] = Registry("adapter")
"""Attach functions ``fn(model, **config) -> model`` (``lora``, ``drm``, ...)."""

LOSSES: Registry[Any] = Registry("loss")
"""Loss terms: module twins of pure functions, each returning ``(loss, dict of named terms)``."""

OBJECTIVES: Registry[Any] = Registry("objective")
"""Training objectives (:class:`~geoadapt.plugins.objectives.Objective` subclasses), by a recipe's ``objective.name``."""

OBJECTIVE_TERMS: Registry[Callable[..., Any]] = Registry("objective term")
"""Terms an objective sums by recipe: ``fn(inputs, **options) -> (value, logged terms)``, weighted by the recipe."""

NETWORKS: Registry[Any] = Registry("network")
"""Auxiliary training networks (the affiliation module's flow, appearance and pose nets)."""

DATASETS: Registry[Any] = Registry("dataset")
"""Data sets with their units and depth caps."""

PROTOCOLS: Registry[Any] = Registry("protocol")
"""Evaluation protocols: :class:`geoadapt.eval.protocol.Protocol` subclasses, each registered in its own file
(``depth``, ``pose``, ``pointmap``, ``intrinsics``); ``geoadapt eval --protocol all`` runs every one."""

EXPORTERS: Registry[Any] = Registry("export format")
"""Checkpoint writers in a family's official format: ``fn(model, state_dict, path)`` with the attribute ``family``
(the family whose official loader reads the file)."""


_entry_points_loaded = False


def load_entry_point_plugins() -> None:
    """Load every entry point of the ``geoadapt.plugins`` group once. A broken plug-in is logged, not fatal."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    for entry_point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            loaded = entry_point.load()
            if callable(loaded) and not isinstance(loaded, type):
                loaded()
        except Exception as error:  # a third-party plug-in must not break `import geoadapt`
            logger.warning("geoadapt plug-in %r (%s) failed to load: %s", entry_point.name, entry_point.value, error)
