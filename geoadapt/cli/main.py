"""Entry point of the ``geoadapt`` console script."""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import List, Optional

# Sub-command modules, in the order ``--help`` shows them. Each defines ``add_parser(subparsers)`` and ``run(args)``.
COMMANDS = [
    "geoadapt.cli.list_cmd",
    "geoadapt.cli.data_cmd",
    "geoadapt.cli.train_cmd",
    "geoadapt.cli.eval_cmd",
    "geoadapt.cli.infer_cmd",
    "geoadapt.cli.export_cmd",
    "geoadapt.cli.demo_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="geoadapt",
        description="Adapt ViT 3D-geometry foundation models (DUSt3R, VGGT) with self-supervision from video.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMANDS:
        module = importlib.import_module(module_name)
        command = module.add_parser(subparsers)
        command.set_defaults(run=module.run)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # Commands with trailing key=value overrides take them anywhere on the line (after options too).
    if extra and hasattr(args, "overrides") and all("=" in item and not item.startswith("-") for item in extra):
        args.overrides = [*args.overrides, *extra]
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
