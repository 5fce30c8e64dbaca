"""The model options shared by ``geoadapt eval`` and ``geoadapt infer`` (built by :func:`geoadapt.eval.load_model`)."""

from __future__ import annotations

import argparse


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """``(--run RUN | --recipe R | --backbone PRESET [--pretrained W]) [--adapters A] [--size N] [--device D]``."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", dest="run_folder", metavar="RUN",
                        help="a finished training run's folder: exactly the model that trained (its recipe, base "
                             "weights, trained base weights and adapters)")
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

    return load_model(recipe=args.recipe, backbone=args.backbone, run=args.run_folder, pretrained=args.pretrained,
                      adapters=args.adapters, device=args.device, image_size=args.size)


POSE_METHOD_CHOICES = ("procrustes", "pnp", "model", "matching")
"""``--pose-method`` of eval and infer: geoadapt.predict.pair_pose.POSE_METHODS, spelt out so that building the
parser imports no torch (a test checks the two agree)."""
