"""Rendering speed of the synthetic generators (frames or pairs per second, after the scene is built).

    python benchmarks/data_render.py --threads 2 --frames 20

Reports the colon renderer at 128x128 and 256x256 (frames/s with frames batched as render_colon_sequence does;
the per-sequence scene build excluded and reported separately) and the generic-scene generator at 128x128 (pairs/s including scene construction).
"""

import argparse
import os
import time

import torch

from geoadapt.data.synthetic.colon import ColonScene, pinhole_from_fov, sample_colon_params
from geoadapt.data.synthetic.scenes import render_scene

from docs_block import add_write_docs_argument, written_to_docs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--pairs", type=int, default=20)
    add_write_docs_argument(parser, "data_render")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)
        print(f"torch threads {torch.get_num_threads()}, load average {os.getloadavg()}")
        for size in (128, 256):
            start = time.perf_counter()
            params = sample_colon_params(1, args.frames)
            scene = ColonScene(params)
            poses = scene.camera_poses()
            built = time.perf_counter()
            K = pinhole_from_fov(params.fov_deg, size, size)
            cpu = time.process_time()
            batch = max(1, 65536 // (size * size))  # as render_colon_sequence batches frames
            for first in range(0, len(poses), batch):
                scene.render_batch(poses[first:first + batch], K, size, size)
            done, cpu = time.perf_counter(), time.process_time() - cpu
            # CPU time is what the renderer costs on an idle machine; wall time depends on the other users.
            print(f"colon {size}x{size}: {args.frames / (done - built):.1f} frames/s wall, "
                  f"{args.frames / cpu:.1f} frames per CPU-second (scene build + poses {built - start:.2f} s wall)")
        start, cpu = time.perf_counter(), time.process_time()
        for seed in range(args.pairs):
            render_scene(seed, 128, 128, num_views=2, num_threads=None)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        print(f"generic scenes 128x128: {args.pairs / wall:.1f} pairs/s wall, {args.pairs / cpu:.1f} pairs per "
              "CPU-second (scene build included)")


if __name__ == "__main__":
    main()
