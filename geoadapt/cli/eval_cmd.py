"""``geoadapt eval``: the paper's evaluation protocols on a registered data set (docs/evaluation.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .model_args import POSE_METHOD_CHOICES, add_model_arguments, model_from_args


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "eval", help="evaluate a model (depth, pose, point-map, intrinsics protocols)",
        description="Evaluate a backbone (optionally with adapters) on a data set; prints a table and writes "
                    "results.json and results.md. Protocols: docs/evaluation.md.")
    add_model_arguments(parser)
    parser.add_argument("--data", required=True, metavar="NAME:ROOT",
                        help="registered data set and its folder, e.g. simcol3d:/data/SimCol3D")
    parser.add_argument("--split", default=None,
                        help="split to evaluate: a split name of the data set or comma-separated sequence names "
                             "(default: every sequence under ROOT)")
    from geoadapt.registry import PROTOCOLS

    parser.add_argument("--protocol", choices=[*PROTOCOLS.names(), "all"], default=None,
                        help="registered protocol to run, or all (default: the recipe's eval.protocol, else all)")
    parser.add_argument("--out", type=Path, default=Path("eval_results"), help="output folder")
    parser.add_argument("--max-depth", type=float, default=None,
                        help="depth cap (data set units; default: the recipe's eval.max_depth, else the data set's)")
    parser.add_argument("--batch-size", type=int, default=4, help="pairs per forward pass")
    parser.add_argument("--num-workers", type=int, default=0, help="DataLoader workers")
    parser.add_argument("--framing", choices=("crop", "pad"), default="crop",
                        help="how frames reach the model's input size when their aspect differs: centre crop or pad "
                             "(never squashed)")
    parser.add_argument("--pose-method", choices=POSE_METHOD_CHOICES, default="procrustes",
                        help="pair pose: both passes' point maps (procrustes), PnP-RANSAC (pnp), the model's own "
                             "poses (model: π³, VGGT) or descriptor matches + PnP-RANSAC (matching: MASt3R)")
    parser.add_argument("--clip-frames", type=int, default=10, help="frames per pose clip (0: no clips)")
    parser.add_argument("--clip-stride", type=int, default=1, help="frame step inside a pose clip")
    parser.add_argument("--clip-methods", default="chain,global",
                        help="comma-separated pose sources of the clips: chain (pair poses), global (recon), "
                             "multiview (the model's own poses of the whole clip in one pass: π³, VGGT)")
    parser.add_argument("--align-iters", type=int, default=300, help="global alignment steps of the clips")
    parser.add_argument("--seed", type=int, default=0, help="seed of the clip sampling (sequence i uses seed + i)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _data_argument(text: str):
    name, sep, root = text.partition(":")
    if not sep or not name or not root:
        raise ValueError(f"--data must be NAME:ROOT (e.g. simcol3d:/data/SimCol3D), got {text!r}")
    from geoadapt.registry import DATASETS

    DATASETS.get(name)  # unknown names fail here, with the close registered ones
    return name, root


def settings_from_args(args: argparse.Namespace, image_size, protocols: str, max_depth):
    """The :class:`~geoadapt.eval.EvalSettings` of the command line's options."""
    from geoadapt.eval import EvalSettings

    return EvalSettings(image_size=image_size, protocols=protocols, max_depth=max_depth,
                        batch_size=args.batch_size, num_workers=args.num_workers, framing_mode=args.framing,
                        pose_method=args.pose_method, clip_frames=args.clip_frames, clip_stride=args.clip_stride,
                        clip_methods=[m for m in args.clip_methods.split(",") if m], seed=args.seed,
                        align_options={"niter": args.align_iters}, progress=not args.no_progress)


def run(args: argparse.Namespace) -> int:
    from geoadapt.eval.evaluate import dataset_depth_cap, dataset_frame_size, evaluate, open_eval_dataset
    from geoadapt.eval.report import format_table, write_report

    name, root = _data_argument(args.data)
    if not Path(root).exists():
        raise FileNotFoundError(f"--data root {root} does not exist")
    loaded = model_from_args(args)
    recipe = loaded.recipe
    max_depth = args.max_depth or (recipe.eval.max_depth if recipe is not None else None) or dataset_depth_cap(name)
    split = args.split.split(",") if args.split and "," in args.split else args.split
    dataset = open_eval_dataset(name, root, split=split)
    # The frames' size matters only when the input size follows it (a recipe's integer data.size).
    image_size = loaded.image_size or loaded.input_size(dataset_frame_size(dataset))
    protocols = args.protocol or (recipe.eval.protocol if recipe is not None else "all")
    settings = settings_from_args(args, image_size, protocols, max_depth)
    results = evaluate(loaded.model, dataset, settings, device=loaded.device)
    results["settings"].update(model=loaded.description, data=f"{name}:{root}", split=args.split or "all",
                               max_depth=max_depth)
    paths = write_report(results, args.out)
    print(format_table(results))
    clips = results["protocols"].get("pose", {}).get("clips")
    if clips is not None:
        print(f"pose clip seeds: {clips['settings']['seeds']}")
    print(f"wrote {paths['json']} and {paths['markdown']}")
    return 0
