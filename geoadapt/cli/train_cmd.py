"""``geoadapt train RECIPE [key=value ...] [--resume PATH] [--out DIR]``: train a recipe (``torchrun`` for DDP)."""

from __future__ import annotations

import argparse
import logging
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
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    return parser


def run(args: argparse.Namespace) -> int:
    import geoadapt
    from geoadapt.train import Trainer

    import os

    # Under torchrun only rank 0 reports progress; the others speak up for warnings and errors.
    level = logging.INFO if os.environ.get("RANK", "0") == "0" else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    recipe = geoadapt.load_recipe(args.recipe, args.overrides)
    out = args.out or Path("runs") / recipe.name
    if args.resume is None and (out / "checkpoint.pt").exists():
        raise SystemExit(f"geoadapt train: {out} already holds a run (checkpoint.pt); continue it with "
                         f"--resume {out / 'checkpoint.pt'} or choose another --out")
    trainer = Trainer(recipe, out, resume=args.resume, progress=not args.no_progress)
    try:
        trainer.fit()
    finally:
        trainer.dist.close()
    if trainer.dist.is_main:
        print(f"finished {trainer.step} steps; outputs in {out}")
    return 0
