"""The model options shared by ``geoadapt eval`` and ``geoadapt infer`` (built by :func:`geoadapt.eval.load_model`)."""

from __future__ import annotations

import argparse
import logging
from typing import Callable


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """``(--recipe R | --backbone PRESET [--pretrained W]) [--adapters A] [--size N] [--device D]``."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--recipe", help="shipped recipe name or .yaml file: its backbone, weights and input size "
                                         "(data.size)")
    source.add_argument("--backbone", help="registered backbone preset (geoadapt list backbones)")
    parser.add_argument("--pretrained", help="backbone weights (file, Hugging Face folder or cached org/name); "
                                             "without any the model is randomly initialised (a warning says so)")
    parser.add_argument("--adapters", help="adapter file (.safetensors from geoadapt.save_adapters or training)")
    parser.add_argument("--size", type=int, default=None,
                        help="square model input size N x N in pixels (default: the recipe's data.size as in "
                             "training: [h, w] as given, an integer as the frames' longer side with their aspect "
                             "kept, none as the frames' own size; 224 x 224 without a recipe)")
    parser.add_argument("--device", default=None, help="cpu, cuda, cuda:1, ... (default: CUDA when available)")


def model_from_args(args: argparse.Namespace):
    """The :class:`~geoadapt.eval.loading.LoadedModel` the parsed options describe."""
    from geoadapt.eval.loading import load_model

    return load_model(recipe=args.recipe, backbone=args.backbone, pretrained=args.pretrained, adapters=args.adapters,
                      device=args.device, image_size=args.size)


USER_ERRORS = (ValueError, KeyError, FileNotFoundError, OSError, TypeError)

POSE_METHOD_CHOICES = ("procrustes", "pnp", "model", "matching")
"""``--pose-method`` of eval and infer: geoadapt.eval.pair_pose.POSE_METHODS, spelt out so that building the
parser imports no torch (a test checks the two agree)."""
"""Exceptions that mean bad input (the CheckpointError and RecipeError of geoadapt are ValueErrors): the commands
report them as one line and exit with status 2 instead of a traceback."""


def run_reporting_errors(command: str, function: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """Run a command's ``function(args)`` with logging on; bad input ends it with one line naming the command."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return function(args)
    except USER_ERRORS as error:
        raise SystemExit(f"geoadapt {command}: {error}") from None
