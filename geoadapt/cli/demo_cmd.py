"""``geoadapt demo``: render a small synthetic colon set, evaluate the bundled model zero-shot, adapt it with
ColonAdapter, evaluate again and write a report folder (see :mod:`geoadapt.demo`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "demo", help="the whole method in minutes on a CPU: zero-shot vs adapted on synthetic colonoscopy",
        description="Renders a small synthetic colonoscopy set (cached), evaluates the bundled pretrained "
                    "dust3r_mini zero-shot (depth and pose), adapts it with LoRA + DRM + the ColonAdapter "
                    "objective on the training sequences, evaluates the held-out sequences again and writes "
                    "report.md with figures to --out. Needs no arguments.")
    parser.add_argument("--out", type=Path, default=Path("geoadapt_demo"), help="report folder (default geoadapt_demo)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="where the rendered data is kept (default ~/.cache/geoadapt/demo_colon)")
    parser.add_argument("--steps", type=int, default=None, help="adaptation steps (default: the recipe's, 120)")
    parser.add_argument("--device", default=None, help="cpu, cuda, cuda:1 ... (default: CUDA when available)")
    parser.add_argument("--frames", type=int, default=24, help="frames per rendered sequence (default 24)")
    parser.add_argument("--recipe", default="colonadapter_demo", help="adaptation recipe (default colonadapter_demo)")
    parser.add_argument("--no-pose-alignment", action="store_true",
                        help="the paper's objective alone: no photometric refinement of the pose net's poses and no "
                             "focal fitted from the video (the demo's default adds both)")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="recipe overrides, e.g. train.lr=1e-3")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def run(args: argparse.Namespace) -> int:
    from geoadapt.demo import DemoSettings, run_demo

    settings = DemoSettings(out=args.out, steps=args.steps, device=args.device, frames=args.frames,
                            recipe=args.recipe, pose_alignment=not args.no_pose_alignment,
                            overrides=tuple(args.overrides), progress=not args.no_progress,
                            **({"cache": args.cache} if args.cache is not None else {}))
    result = run_demo(settings)
    print(result["table"])
    print(f"report: {result['report']} ({result['seconds']:.0f} s)")
    return 0
