"""``geoadapt list``: every registry of :mod:`geoadapt.registry` (backbones, adapters, losses, protocols, ...) and
the shipped recipes."""

from __future__ import annotations

import argparse
from typing import Dict, List


def registries() -> Dict[str, List[str]]:
    """``{kind: names}`` of every :class:`~geoadapt.registry.Registry` instance in :mod:`geoadapt.registry`, in the
    order they are defined and keyed by their variable name in lower case (``BACKBONES`` -> ``backbones``), then
    the recipes."""
    import geoadapt
    from geoadapt import registry

    kinds = {name.lower(): value.names() for name, value in vars(registry).items()
             if isinstance(value, registry.Registry)}
    kinds["recipes"] = geoadapt.list_recipes()
    return kinds


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("list", help="list every registry (backbones, adapters, losses, protocols, ...) "
                                                "and the recipes")
    parser.add_argument("kind", nargs="?", choices=list(registries()), help="show one kind only")
    return parser


def run(args: argparse.Namespace) -> int:
    for kind, names in registries().items():
        if args.kind and kind != args.kind:
            continue
        print(f"{kind} ({len(names)}):")
        for name in names:
            print(f"  {name}")
    return 0
