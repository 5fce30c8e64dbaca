"""geoadapt.recon.global_align against DUSt3R's own global aligner (PointCloudOptimizer) on the same synthetic edges.

DUSt3R is not a dependency: check it out outside this repository and put it on PYTHONPATH (it needs ``roma``)::

    PYTHONPATH=/tmp/official_dust3r python benchmarks/compare_official_aligner.py --frames 10 30 --graph complete

Both run with DUSt3R's demo settings (init "mst", 300 Adam steps, lr 0.01, cosine), alternating between the two
``--repeats`` times so machine load hits both alike; the median time and the errors against the ground truth
(after Sim(3) alignment of the camera centres) are printed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from geoadapt.recon import global_align, make_pair_graph, synthetic_scene

from docs_block import add_write_docs_argument, written_to_docs


def run_official(edges, niter: int, lr: float, schedule: str):
    from dust3r.cloud_opt import GlobalAlignerMode, global_aligner  # noqa: PLC0415 (optional, outside the repo)

    output = {
        "view1": {"idx": [e.i for e in edges]},
        "view2": {"idx": [e.j for e in edges]},
        "pred1": {"pts3d": torch.stack([e.pts_i for e in edges]), "conf": torch.stack([e.conf_i for e in edges])},
        "pred2": {"pts3d_in_other_view": torch.stack([e.pts_j for e in edges]),
                  "conf": torch.stack([e.conf_j for e in edges])},
    }
    start = time.perf_counter()
    scene = global_aligner(output, device="cpu", mode=GlobalAlignerMode.PointCloudOptimizer, verbose=False)
    loss = scene.compute_global_alignment(init="mst", niter=niter, schedule=schedule, lr=lr)
    seconds = time.perf_counter() - start
    with torch.no_grad():
        depth = torch.stack(scene.get_depthmaps())
        return (seconds, float(loss), scene.get_im_poses().detach(), depth, scene.get_focals().detach().flatten(),
                torch.stack(scene.get_pts3d()))


def run_ours(edges, niter: int, lr: float, schedule: str):
    start = time.perf_counter()
    rec = global_align(edges, niter=niter, lr=lr, schedule=schedule)
    seconds = time.perf_counter() - start
    return seconds, rec.loss, rec.world_from_cam, rec.depth, rec.focal, rec.points


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[10, 30])
    parser.add_argument("--graph", default="complete")
    parser.add_argument("--height", type=int, default=32)
    parser.add_argument("--width", type=int, default=48)
    parser.add_argument("--niter", type=int, default=300)
    parser.add_argument("--lr", type=float, default=0.01)
    parser.add_argument("--schedule", default="cosine")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    add_write_docs_argument(parser, "compare_official_aligner")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)
        print(f"graph={args.graph} image={args.height}x{args.width} niter={args.niter} lr={args.lr} "
              f"schedule={args.schedule} threads={args.threads} repeats={args.repeats}")
        print("| frames | edges | aligner | median time (s) | loss | ATE (rel.) | rot (deg) | depth abs_rel | points rel | focal rel |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for frames in args.frames:
            pairs = make_pair_graph(frames, args.graph)
            scene = synthetic_scene(frames, pairs, height=args.height, width=args.width, seed=args.seed)
            results = {"dust3r": [], "geoadapt": []}
            for _ in range(args.repeats):
                for name, runner in (("dust3r", run_official), ("geoadapt", run_ours)):
                    torch.manual_seed(args.seed)
                    results[name].append(runner(scene.edges, args.niter, args.lr, args.schedule))
            for name, runs in results.items():
                seconds = statistics.median(r[0] for r in runs)
                _, loss, *estimate = runs[-1]
                err = scene.errors(*estimate)
                print(f"| {frames} | {len(pairs)} | {name} | {seconds:.2f} | {loss:.4f} | {err['ate']:.4f} | "
                      f"{err['rot_deg']:.3f} | {err['depth_abs_rel']:.4f} | {err['points_rel']:.4f} | "
                      f"{err['focal_rel']:.4f} |", flush=True)


if __name__ == "__main__":
    main()
