"""Time and memory of geoadapt.recon global alignment for 10, 30 and 100 frames of synthetic pairwise predictions.

    python benchmarks/global_alignment.py                      # defaults below; ~5 minutes on one CPU core
    python benchmarks/global_alignment.py --frames 10 30 --graphs complete swin-5 --device cuda

Each configuration runs in a fresh subprocess; "peak memory" is the growth of the process's peak resident set
(CPU) or of ``torch.cuda.max_memory_allocated`` (GPU) during alignment, after the edges exist and after a warm-up
run on a tiny scene. Errors are
against the ground truth after a Sim(3) fit of all points (see ``SyntheticScene.errors``).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import torch

from geoadapt.recon import (global_align, make_pair_graph, synthetic_scene, windowed_align,
                            windowed_pair_graph)

from docs_block import add_write_docs_argument, written_to_docs
from measure import child_result


def run_one(frames: int, graph: str, height: int, width: int, niter: int, device: str, window: int,
            overlap: int) -> dict:
    if graph == "windowed":
        pairs = windowed_pair_graph(frames, window, overlap)
    else:
        pairs = make_pair_graph(frames, graph)
    # Warm up on a tiny scene first, so lazy imports and allocator pools do not count as the run's memory.
    global_align(synthetic_scene(3, make_pair_graph(3, "complete"), height=8, width=8).edges, niter=2, device=device)
    scene = synthetic_scene(frames, pairs, height=height, width=width, seed=0)
    edges = [type(e)(e.i, e.j, *(t.to(device) for t in (e.pts_i, e.pts_j, e.conf_i, e.conf_j))) for e in scene.edges]
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.max_memory_allocated()
    else:
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    start = time.perf_counter()
    if graph == "windowed":
        rec = windowed_align(edges, window=window, overlap=overlap, niter=niter)
    else:
        rec = global_align(edges, niter=niter)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        peak = torch.cuda.max_memory_allocated() - base
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - base
    seconds = time.perf_counter() - start
    errors = scene.errors(rec.world_from_cam, rec.depth, rec.focal, rec.points)
    return {"frames": frames, "graph": graph if graph != "windowed" else f"windowed-{window}/{overlap}",
            "edges": len(pairs), "seconds": seconds, "peak_mib": peak / 2 ** 20, "loss": rec.loss, **errors}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[10, 30, 100])
    parser.add_argument("--graphs", nargs="+", default=["complete", "swin-5", "windowed"],
                        help="pair graphs (make_pair_graph names) and/or 'windowed'; complete is skipped above "
                             "--max-complete frames")
    parser.add_argument("--max-complete", type=int, default=30)
    parser.add_argument("--height", type=int, default=32)
    parser.add_argument("--width", type=int, default=48)
    parser.add_argument("--niter", type=int, default=300)
    parser.add_argument("--window", type=int, default=10)
    parser.add_argument("--overlap", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    add_write_docs_argument(parser, "global_alignment")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)
        if args.child:
            result = run_one(args.frames[0], args.graphs[0], args.height, args.width, args.niter, args.device,
                             args.window, args.overlap)
            print(json.dumps(result))
            return
        print(f"image={args.height}x{args.width} niter={args.niter} device={args.device} threads={args.threads}")
        print("| frames | graph | edges | time (s) | peak memory (MiB) | loss | ATE (rel.) | rot (deg) "
              "| depth abs_rel |")
        print("|---|---|---|---|---|---|---|---|---|")
        for frames in args.frames:
            for graph in args.graphs:
                if graph == "complete" and frames > args.max_complete:
                    continue
                command = [sys.executable, __file__, "--child", "--frames", str(frames), "--graphs", graph,
                           "--height", str(args.height), "--width", str(args.width), "--niter", str(args.niter),
                           "--window", str(args.window), "--overlap", str(args.overlap), "--device", args.device,
                           "--threads", str(args.threads)]
                r = child_result(command)
                print(f"| {r['frames']} | {r['graph']} | {r['edges']} | {r['seconds']:.2f} | {r['peak_mib']:.0f} | "
                      f"{r['loss']:.4f} | {r['ate']:.4f} | {r['rot_deg']:.3f} | {r['depth_abs_rel']:.4f} |", flush=True)


if __name__ == "__main__":
    main()
