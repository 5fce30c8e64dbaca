"""``geoadapt export``: a training run's adapted model as a checkpoint in the family's official format."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from geoadapt.export import EXPORT_FORMATS, GEOADAPT_FORMAT

    parser = subparsers.add_parser(
        "export", help="write a run's adapted model as an official checkpoint (LoRA merged)",
        description="Merge a finished run's LoRA into the base weights, with its trained base weights, and write "
                    "the result where the official tools read it: dust3r-pth (an official DUSt3R .pth), vggt (the "
                    "official VGGT state dict) or safetensors (the geoadapt format, any family). A model with the "
                    "DRM attached cannot be held by the official architectures: it is written in the geoadapt "
                    "format instead, and a warning says so.")
    # Not "run": the parser's defaults keep each command's function under that name.
    parser.add_argument("run_folder", metavar="RUN", type=Path, help="a finished training run's folder")
    parser.add_argument("--format", choices=EXPORT_FORMATS, default=GEOADAPT_FORMAT, help="checkpoint format")
    parser.add_argument("--out", type=Path, required=True, help="the file to write")
    return parser


def run(args: argparse.Namespace) -> int:
    from geoadapt.export import export_run

    written = export_run(args.run_folder, args.out, args.format)
    print(f"wrote {written}")
    return 0
