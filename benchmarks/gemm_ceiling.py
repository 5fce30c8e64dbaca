"""How fast can this CPU run DUSt3R ViT-L's matrix products at all? GFLOP/s per GEMM library, per layer shape.

    python benchmarks/gemm_ceiling.py --threads 1

The backbone's forward at 224 px is almost all ``addmm`` (a ViT is its linear layers), so the best GEMM rate found
here bounds any implementation's speed: ``FLOPs / best rate`` is the time of a forward with nothing but
products, all at that rate. Shapes: ``[M, K] x [K, N]`` of one pair at 224 px (M = 392 encoder tokens, both
views; 196 decoder tokens, one view per decoder). Libraries: torch's ``F.linear`` (MKL here), oneDNN with the
weight pre-packed for M (``torch.ops.mkldnn._linear_pointwise``, what inductor's CPU freezing uses), and NumPy's
BLAS (OpenBLAS in the PyPI wheels).
"""

from __future__ import annotations

import argparse
import time
from typing import Callable, Dict

import numpy as np
import torch

from docs_block import add_write_docs_argument, written_to_docs

# name -> (M, K, N) of ViT-L DUSt3R at 224 px, one pair
SHAPES = {
    "encoder qkv": (392, 1024, 3072), "encoder proj": (392, 1024, 1024),
    "encoder fc1": (392, 1024, 4096), "encoder fc2": (392, 4096, 1024),
    "decoder qkv": (196, 768, 2304), "decoder proj / q / k / v": (196, 768, 768),
    "decoder fc1": (196, 768, 3072), "decoder fc2": (196, 3072, 768),
}


def cpu_seconds(run: Callable[[], object], repeats: int) -> float:
    """Process CPU time of one call, the mean of ``repeats`` after one warm-up call."""
    run()
    started = time.process_time()
    for _ in range(repeats):
        run()
    return (time.process_time() - started) / repeats


def rates(m: int, k: int, n: int, repeats: int) -> Dict[str, float]:
    """GFLOP/s of ``[m, k] x [k, n] + bias`` per library."""
    x, weight, bias = torch.randn(m, k), torch.randn(n, k), torch.randn(n)
    packed = torch.ops.mkldnn._reorder_linear_weight(weight, m)
    x_np, weight_np = x.numpy(), weight.numpy().T.copy()
    runs = {
        "torch F.linear": lambda: torch.nn.functional.linear(x, weight, bias),
        "oneDNN pre-packed": lambda: torch.ops.mkldnn._linear_pointwise(x, packed, bias, "none", [], ""),
        "numpy BLAS": lambda: x_np @ weight_np,
    }
    flops = 2.0 * m * k * n
    return {name: flops / cpu_seconds(run, repeats) / 1e9 for name, run in runs.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=8)
    add_write_docs_argument(parser, "gemm_ceiling")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)
        libraries = ["torch F.linear", "oneDNN pre-packed", "numpy BLAS"]
        print(f"torch {torch.__version__}, numpy {np.__version__}, {args.threads} thread(s); GFLOP/s of CPU time"
              " (with more than one thread: per second of CPU time, summed over the threads)")
        print("| layer | M x K x N | " + " | ".join(libraries) + " |")
        print("|---|---|" + "---|" * len(libraries))
        best = 0.0
        for name, (m, k, n) in SHAPES.items():
            measured = rates(m, k, n, args.repeats)
            best = max(best, *measured.values())
            print(f"| {name} | {m} x {k} x {n} | " + " | ".join(f"{measured[lib]:.1f}" for lib in libraries) + " |",
                  flush=True)
        print(f"best rate: {best:.1f} GFLOP/s")


if __name__ == "__main__":
    main()
