"""``geoadapt train RECIPE [key=value ...] [--resume PATH | --overwrite] [--out DIR]``: train a recipe (``torchrun`` for DDP)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "train", help="train a recipe (adapters on a backbone, or a supervised pretraining)",
        description="Train a shipped recipe (geoadapt list recipes) or a YAML file. Overrides key.sub=value are "
                    "typed by the recipe schema (docs/reference/recipes.md). Several GPUs or CPU processes: "
                    "torchrun --nproc_per_node N -m geoadapt.cli.main train RECIPE ...")
    parser.add_argument("recipe", help="shipped recipe name or path to a .yaml file")
    parser.add_argument("overrides", nargs="*", metavar="key=value",
                        help="recipe overrides, e.g. train.steps=100 data.root=/data adapters.lora.rank=8")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<recipe name>)")
    parser.add_argument("--resume", type=Path, default=None,
                        help="continue exactly from a checkpoint file (or a folder holding checkpoint.pt)")
    parser.add_argument("--overwrite", action="store_true",
                        help="start afresh in an --out folder that holds an earlier run (its files are removed)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    return parser


def run(args: argparse.Namespace) -> int:
    import geoadapt
    from geoadapt.train import Trainer

    if args.resume is not None and args.overwrite:
        raise SystemExit("geoadapt train: --resume continues a run and --overwrite starts one afresh; give one")
    recipe = geoadapt.load_recipe(args.recipe, args.overrides)
    out = args.out or Path("runs") / recipe.name
    trainer = Trainer(recipe, out, resume=args.resume, progress=not args.no_progress, overwrite=args.overwrite)
    try:
        trainer.fit()
    finally:
        trainer.dist.close()
    if trainer.dist.is_main:
        print(f"finished {trainer.step} steps; outputs in {out}")
    return 0
