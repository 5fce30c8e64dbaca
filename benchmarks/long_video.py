"""Long videos: peak memory, time and trajectory accuracy of ``geoadapt infer --align`` on a synthetic colon video.

    python benchmarks/long_video.py --frames 100 1000            # memory and time, --align windowed
    python benchmarks/long_video.py --frames 10000               # the 10,000-frame run (renders 10,000 frames once)
    python benchmarks/long_video.py --accuracy 100 --modes none windowed global
    python benchmarks/long_video.py --frames --accuracy 1000 --modes none windowed --chain-scale depth shared

The video (``geoadapt.data.synthetic.colon``, seed 0, 128 x 128) is rendered once per length and cached as PNG
frames with its ground-truth poses under ``--cache``. Each run is its own process running the bundled
``dust3r_mini`` through :func:`geoadapt.infer.reconstruct_video` (or the frame-to-frame chaining of ``--align
none``); peak memory is that process's VmHWM (peak resident set, /proc/self/status) read after the streaming loop
and again after the final assembly (trajectory, voxel cloud), minus its VmHWM right after the model is built, so
allocator caching cannot hide growth. ATE (Sim(3), camera centres) and RPE (delta 1, after Sim(3)) are against the
renderer's poses.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import List

import numpy as np

from docs_block import add_write_docs_argument, written_to_docs
from measure import child_result, process_status_mib


def _vmhwm_mib() -> float:
    peak = process_status_mib("VmHWM")
    if peak is None:
        raise RuntimeError("no VmHWM in /proc/self/status (Linux only)")
    return peak


def render_cached(cache: Path, frames: int, size: int, seed: int) -> Path:
    """The folder of ``frames`` rendered colon frames (rendered now unless cached) with ``poses.npy``."""
    import cv2

    from geoadapt.data.synthetic.colon import render_colon_sequence

    folder = cache / f"colon_seed{seed}_{frames}_{size}px"
    if (folder / "poses.npy").is_file():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    sequence = render_colon_sequence(seed, frames, size, size)
    for t, image in enumerate(sequence.images):
        cv2.imwrite(str(folder / f"{t:06d}.png"), (image[..., ::-1] * 255).round().astype(np.uint8))
    np.save(folder / "poses.npy", sequence.world_from_cam)
    return folder


def run_child(folder: Path, mode: str, window: int, overlap: int, niter: int, graph: str, chain_scale: str,
              out: Path, resume: bool = False) -> dict:
    import torch

    import geoadapt
    from geoadapt.eval.metrics import ate_sim3, rpe
    from geoadapt.infer.frames import open_frames
    from geoadapt.infer.pipeline import run_inference
    from geoadapt.infer.video import VideoSettings, reconstruct_video
    from geoadapt.predict.windows import WindowSettings
    from geoadapt.infer.writers import read_tum

    torch.set_num_threads(1)
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    source = open_frames(folder)
    base = _vmhwm_mib()
    start, cpu_start = time.perf_counter(), time.process_time()
    if mode == "none":
        summary = run_inference(model, source, out, image_size=(128, 128), progress=False, points_per_frame=1024)
        streamed = _vmhwm_mib()
    else:
        settings = VideoSettings(align=mode, window=window, overlap=overlap, max_global_frames=10 ** 6,
                                 chain_scale=chain_scale, pairs=WindowSettings(graph=graph, niter=niter))
        summary, streamed = reconstruct_video_measured(model, source, out, settings, reconstruct_video, resume)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    _, poses = read_tum(out / "poses_tum.txt")
    truth = np.load(folder / "poses.npy")
    errors = rpe(poses, truth)
    chain = json.loads((out / "chain.json").read_text()) if (out / "chain.json").is_file() else {}
    return {"frames": len(source), "mode": mode, "chain_scale": chain_scale, "seconds": seconds, "cpu_seconds": cpu,
            "frames_per_s": len(source) / seconds, "peak_stream_mib": streamed - base,
            "peak_total_mib": _vmhwm_mib() - base, "base_mib": base, "ate": ate_sim3(poses, truth),
            "rpe_trans": errors["trans"], "rpe_rot_deg": errors["rot_deg"],
            "path_length": float(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum()),
            "point_ate": float(np.sqrt(np.square(truth[:, :3, 3] - truth[:, :3, 3].mean(0)).sum(1).mean())),
            "max_residual": chain.get("max_residual"), "unreliable": len(chain.get("unreliable", [])),
            "windows": summary.get("windows"), "predicted_windows": summary.get("predicted_windows"),
            "cloud_points": summary["points"]}


def reconstruct_video_measured(model, source, out, settings, reconstruct_video, resume):
    """reconstruct_video, with the VmHWM read between the streaming loop and the assembly."""
    import geoadapt.infer.video as video

    marks = {}
    assemble = video._assemble

    def measured(*args, **kwargs):
        marks["streamed"] = _vmhwm_mib()
        return assemble(*args, **kwargs)

    video._assemble = measured
    try:
        summary = reconstruct_video(model, source, out, image_size=(128, 128), settings=settings, progress=False,
                                    points_per_frame=1024, resume=resume)
    finally:
        video._assemble = assemble
    return summary, marks["streamed"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="*", default=[100, 1000], help="lengths for memory and time")
    parser.add_argument("--accuracy", type=int, default=None, help="length for the accuracy comparison")
    parser.add_argument("--modes", nargs="+", default=["none", "windowed", "global"])
    parser.add_argument("--window", type=int, default=16)
    parser.add_argument("--overlap", type=int, default=4)
    parser.add_argument("--graph", default="swin-2")
    parser.add_argument("--chain-scale", choices=("depth", "shared"), nargs="+", default=["depth"],
                        help="windowed: how windows are scaled (the lengths run with the first; accuracy with each)")
    parser.add_argument("--niter", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "geoadapt_long_video")
    parser.add_argument("--resume", action="store_true",
                        help="keep the windows a stopped or earlier run left (assembly measured again, windows not)")
    parser.add_argument("--child", nargs=2, metavar=("FOLDER", "MODE"), help=argparse.SUPPRESS)
    add_write_docs_argument(parser, "long_video")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        if args.child:
            folder, mode = Path(args.child[0]), args.child[1]
            out = args.cache / "runs" / f"{folder.name}_{mode}_{args.chain_scale[0]}"
            import shutil

            if not args.resume:
                shutil.rmtree(out, ignore_errors=True)
            print(json.dumps(run_child(folder, mode, args.window, args.overlap, args.niter, args.graph,
                                       args.chain_scale[0], out, args.resume)))
            return
        jobs = [(frames, "windowed", args.chain_scale[0]) for frames in args.frames]
        if args.accuracy:
            jobs += [(args.accuracy, mode, scale) for mode in args.modes
                     for scale in (args.chain_scale if mode == "windowed" else args.chain_scale[:1])]
        results = []
        for frames, mode, scale in jobs:
            folder = render_cached(args.cache, frames, 128, args.seed)
            command = [sys.executable, __file__, "--child", str(folder), mode, "--window", str(args.window),
                       "--overlap", str(args.overlap), "--graph", args.graph, "--niter", str(args.niter),
                       "--chain-scale", scale, "--cache", str(args.cache), *(["--resume"] if args.resume else [])]
            results.append(child_result(command))
            print(json.dumps(results[-1]), file=sys.stderr, flush=True)
        print(f"`--window {args.window} --overlap {args.overlap}`, `{args.graph}` pairs, {args.niter} alignment steps "
              f"per window, 128 x 128, bundled `dust3r_mini`, 1 torch thread"
              + (f"; `--chain-scale {args.chain_scale[0]}`." if args.frames else "."))
        print()
        print(_tables(results[:len(args.frames)], results[len(args.frames):]))


def _tables(lengths: List[dict], accuracy: List[dict]) -> str:
    """Markdown tables of the memory and time runs and of the accuracy runs."""
    lines = []
    if lengths:
        lines += ["| frames | windows (predicted now) | CPU time (s) | wall time (s) | frames/s | "
                  "peak memory, streaming (MiB) | peak memory, with assembly (MiB) | cloud points |",
                  "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['frames']:,} | {r['windows']} ({r['predicted_windows']}) | {r['cpu_seconds']:.1f} | "
                  f"{r['seconds']:.1f} | {r['frames_per_s']:.2f} | {r['peak_stream_mib']:.0f} | "
                  f"{r['peak_total_mib']:.0f} | {r['cloud_points']:,} |" for r in lengths]
    if accuracy:
        path = accuracy[0]["path_length"]
        lines += [""] if lines else []
        lines += [f"{accuracy[0]['frames']:,} frames, path {path:.1f} long; a trajectory "
                  f"collapsed to one point scores ATE {accuracy[0]['point_ate']:.2f}:", "",
                  "| `--align` | `--chain-scale` | ATE | RPE trans | RPE rot (deg) | unreliable windows | cloud points | "
                  "CPU time (s) |", "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['mode']} | {r['chain_scale'] if r['mode'] == 'windowed' else '-'} | {r['ate']:.2f} | "
                  f"{r['rpe_trans']:.2f} | {r['rpe_rot_deg']:.2f} | {r['unreliable'] if r['mode'] != 'none' else '-'} | "
                  f"{r['cloud_points']:,} | {r['cpu_seconds']:.1f} |"
                  for r in accuracy]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
