"""``geoadapt infer``: depth, confidence, intrinsics, poses and a fused point cloud from a folder of frames or a
video (outputs: :mod:`geoadapt.infer.pipeline`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .model_args import POSE_METHOD_CHOICES, add_model_arguments, model_from_args


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "infer", help="predict depth, poses and a point cloud from frames or a video",
        description="Run a backbone (optionally with adapters) on every frame of a recording. Writes per-frame "
                    "depth (.npy + colour-mapped .png) and confidence, intrinsics.json, poses_tum.txt (TUM), "
                    "cloud.ply and trajectory.png. Resumes where it stopped when run again on the same --out.")
    add_model_arguments(parser)
    parser.add_argument("--input", required=True, type=Path, help="folder of frames, or a video file")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: <input name>_geoadapt)")
    parser.add_argument("--calib", type=Path, default=None,
                        help="calibration at the frames' resolution: an EndoMapper *_geometrical.xml (Kannala-Brandt; "
                             "frames are undistorted), JSON {K} or {fx, fy, cx, cy}, or a text file of 9 (K) or 4 "
                             "(fx fy cx cy) numbers; the point cloud then uses it")
    parser.add_argument("--framing", choices=("crop", "pad"), default="crop",
                        help="frames whose aspect differs from the model input's: centre crop or pad (never squashed)")
    parser.add_argument("--batch-size", type=int, default=4, help="pairs per forward pass")
    parser.add_argument("--pose-method", choices=POSE_METHOD_CHOICES, default="procrustes",
                        help="pair pose: both passes' point maps (procrustes), PnP-RANSAC (pnp), the model's own "
                             "poses (model: π³, VGGT) or descriptor matches + PnP-RANSAC (matching: MASt3R)")
    parser.add_argument("--points-per-frame", type=int, default=4096, help="points each frame adds to cloud.ply")
    parser.add_argument("--min-conf", type=float, default=0.0, help="confidence below which points are dropped")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_alignment_arguments(parser)
    return parser


def _add_alignment_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("whole-video alignment (--align global / windowed)")
    group.add_argument("--align", choices=("none", "global", "windowed"), default="none",
                       help="none: chain pair poses frame to frame (they drift); global: align every frame at once "
                            "(short clips); windowed: align overlapping windows and chain them by Sim(3) (long "
                            "videos, memory flat in the length)")
    group.add_argument("--window", type=int, default=16, help="frames per window (windowed)")
    group.add_argument("--overlap", type=int, default=4, help="frames shared by consecutive windows (windowed)")
    group.add_argument("--chain-scale", choices=("depth", "shared"), default="depth",
                       help="each window's scale: depth: that of the model's single-view depth of its frames (drift "
                            "does not accumulate; steps at window boundaries); shared: fitted on the frames it shares "
                            "with the previous window (scale drift accumulates)")
    group.add_argument("--window-graph", default="swin-2",
                       help="pairs inside a window for pair models (swin-K, logwin-K, complete)")
    group.add_argument("--align-iters", type=int, default=100, help="global-alignment steps per window")
    group.add_argument("--align-stride", type=int, default=4,
                       help="alignment on point maps subsampled by this stride (outputs stay at full resolution)")
    group.add_argument("--keyframe-motion", type=float, default=0.0,
                       help="skip frames whose 32x32 grey thumbnail differs from the last keyframe's by less than "
                            "this mean absolute difference (0: every frame)")
    group.add_argument("--resume", action="store_true",
                       help="continue a stopped --align global/windowed run in --out without recomputing its finished "
                            "windows (--align none always resumes)")


def run(args: argparse.Namespace) -> int:
    from geoadapt.infer.frames import open_frames
    from geoadapt.infer.pipeline import run_inference

    # Everything that can fail on bad input is checked before the model is built or any frame predicted.
    if args.align != "none" and args.calib is not None:
        raise ValueError("--calib is used by --align none only: --align global / windowed estimate the focal")
    if args.align != "none" and args.pose_method != "procrustes":
        raise ValueError(f"--pose-method {args.pose_method} is used by --align none only: --align global / windowed "
                         "place the frames by global alignment (pair models) or the model's own poses (multi-view "
                         "models: VGGT, π³)")
    source = open_frames(args.input, calibration=args.calib)
    loaded = model_from_args(args)
    out = args.out or args.input.with_name(f"{args.input.stem}_geoadapt")
    if args.align != "none":
        return _run_aligned(args, source, loaded, out)
    summary = run_inference(loaded.model, source, out, image_size=loaded.input_size(source.size),
                            framing_mode=args.framing, calibration=source.K, batch_size=args.batch_size,
                            pose_method=args.pose_method, points_per_frame=args.points_per_frame,
                            min_conf=args.min_conf, device=loaded.device, progress=not args.no_progress,
                            description=loaded.description)
    print(f"{summary['frames']} frames ({summary['predicted']} predicted now), {summary['points']} points; "
          f"outputs in {out}")
    return 0


def _run_aligned(args: argparse.Namespace, source, loaded, out: Path) -> int:
    from geoadapt.infer.video import VideoSettings, reconstruct_video
    from geoadapt.predict.windows import WindowSettings

    settings = VideoSettings(align=args.align, window=args.window, overlap=args.overlap,
                             min_motion=args.keyframe_motion, chain_scale=args.chain_scale,
                             pairs=WindowSettings(graph=args.window_graph, niter=args.align_iters,
                                                  stride=args.align_stride, batch_size=args.batch_size))
    summary = reconstruct_video(loaded.model, source, out, image_size=loaded.input_size(source.size),
                                settings=settings, framing_mode=args.framing, points_per_frame=args.points_per_frame,
                                resume=args.resume, device=loaded.device, progress=not args.no_progress,
                                description=loaded.description)
    unreliable = summary["unreliable_windows"]
    print(f"{summary['frames']} frames in {summary['windows']} window(s) ({summary['predicted_windows']} predicted "
          f"now), {summary['points']} points; outputs in {out}"
          + (f"; windows {unreliable} chained with a residual over {settings.residual_threshold} (chain.json)"
             if unreliable else ""))
    return 0
