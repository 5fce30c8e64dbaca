"""``geoadapt list``: the registered backbones, adapters, losses, objectives and their terms, networks, data sets and
shipped recipes."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("list", help="list registered backbones, adapters, losses, objectives and recipes")
    parser.add_argument("kind", nargs="?", choices=["backbones", "adapters", "losses", "objectives", "objective_terms",
                                                   "networks", "datasets", "recipes"], help="show one kind only")
    return parser


def run(args: argparse.Namespace) -> int:
    import geoadapt
    from geoadapt import registry

    kinds = {
        "backbones": registry.BACKBONES.names(),
        "adapters": registry.ADAPTERS.names(),
        "losses": registry.LOSSES.names(),
        "objectives": registry.OBJECTIVES.names(),
        "objective_terms": registry.OBJECTIVE_TERMS.names(),
        "networks": registry.NETWORKS.names(),
        "datasets": registry.DATASETS.names(),
        "recipes": geoadapt.list_recipes(),
    }
    for kind, names in kinds.items():
        if args.kind and kind != args.kind:
            continue
        print(f"{kind} ({len(names)}):")
        for name in names:
            print(f"  {name}")
    return 0
