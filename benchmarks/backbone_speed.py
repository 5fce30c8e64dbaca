"""Forward-pass speed of geoadapt backbones: pairs (or view sets) per second, peak memory, FLOPs, GPU peak fraction.

Examples::

    python benchmarks/backbone_speed.py --preset dust3r_vitl_224_linear --size 224 --batch 1 --threads 1
    python benchmarks/backbone_speed.py --preset dust3r_vitl_512_dpt --size 384x512 --batch 16 \\
        --device cuda --dtype bfloat16
    # the same random weights in the official implementation, timed alternately in this process:
    python benchmarks/backbone_speed.py --preset dust3r_vitl_224_linear --size 224 --threads 1 \\
        --official /path/to/naver/dust3r

Random weights are fine for timing. FLOPs are counted from the operator shapes (``torch.utils.flop_counter`` on
the meta device: matrix products, convolutions and attention; elementwise work is not counted).
To add a family, register an input builder in ``INPUT_BUILDERS`` (and, optionally, an official reference runner
in ``OFFICIAL_RUNNERS``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Callable, Dict, List, Optional, Tuple

import torch

import geoadapt

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}

# Dense peak TFLOP/s per GPU model (tensor cores for bf16/fp16, plain CUDA cores for fp32), from vendor sheets.
GPU_PEAK_TFLOPS = {
    "H200": {"bfloat16": 989.0, "float16": 989.0, "float32": 67.0},
    "H100 SXM": {"bfloat16": 989.0, "float16": 989.0, "float32": 67.0},
    "H100 PCIe": {"bfloat16": 756.0, "float16": 756.0, "float32": 51.0},
    "H100": {"bfloat16": 989.0, "float16": 989.0, "float32": 67.0},
    "A100": {"bfloat16": 312.0, "float16": 312.0, "float32": 19.5},
    "L40S": {"bfloat16": 362.0, "float16": 362.0, "float32": 91.6},
    "RTX 4090": {"bfloat16": 165.0, "float16": 165.0, "float32": 82.6},
}


def dust3r_inputs(batch: int, height: int, width: int, device: torch.device) -> torch.Tensor:
    """``[B, 2, 3, H, W]`` pairs in [0, 1]."""
    return torch.rand(batch, 2, 3, height, width, device=device)


# family -> input builder (batch, H, W, device) -> the backbone's forward input
INPUT_BUILDERS: Dict[str, Callable[[int, int, int, torch.device], torch.Tensor]] = {"dust3r": dust3r_inputs}


def dust3r_official_runner(model, checkout: str) -> Tuple[Callable[[torch.Tensor], object], Callable]:
    """The official ``AsymmetricCroCo3DStereo`` (from a naver/dust3r checkout with its croco submodule) holding
    ``model``'s weights: returns ``(run(images [B, 2, 3, H, W] in [0, 1]), to_points(result) -> [B, 2, H, W, 3])``."""
    sys.path.insert(0, checkout)
    from dust3r.model import AsymmetricCroCo3DStereo  # noqa: E402  (outside this repository, on purpose)

    kwargs = dict(model.config)
    kwargs.update(patch_embed_cls="PatchEmbedDust3R", landscape_only=False)  # what the official loader builds
    for name in ("img_size", "depth_mode", "conf_mode"):
        kwargs[name] = tuple(kwargs[name])
    official = AsymmetricCroCo3DStereo(**kwargs).eval()
    official.load_state_dict(model.state_dict(), strict=True)
    official.to(next(model.parameters()).device)

    def run(images):
        batch, _, _, height, width = images.shape
        shape = torch.tensor([[height, width]] * batch, dtype=torch.int32, device=images.device)
        views = [dict(img=(images[:, v] - 0.5) / 0.5, true_shape=shape, instance=[f"{v}_{i}" for i in range(batch)])
                 for v in (0, 1)]
        return official(*views)

    def to_points(result):
        return torch.stack((result[0]["pts3d"], result[1]["pts3d_in_other_view"]), dim=1)

    return run, to_points


OFFICIAL_RUNNERS = {"dust3r": dust3r_official_runner}


def parse_size(text: str) -> Tuple[int, int]:
    """``"224"`` -> (224, 224); ``"384x512"`` -> (H, W) = (384, 512)."""
    parts = text.lower().split("x")
    if len(parts) == 1:
        return int(parts[0]), int(parts[0])
    return int(parts[0]), int(parts[1])


def count_flops(preset: str, height: int, width: int) -> float:
    """FLOPs of one forward item (one pair for DUSt3R) counted on the meta device."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        model = geoadapt.create_backbone(preset)
        images = INPUT_BUILDERS[model.family](1, height, width, torch.device("meta"))
        counter = FlopCounterMode(display=False)
        with counter, torch.no_grad():
            model(images) if model.family != "dust3r" else model._pass(images[:, 0], images[:, 1])
    return float(counter.get_total_flops())


def gpu_peak(device: torch.device, dtype: str) -> Optional[Tuple[str, float]]:
    if device.type != "cuda":
        return None
    name = torch.cuda.get_device_name(device)
    for key, peaks in GPU_PEAK_TFLOPS.items():  # ordered from specific to generic
        if key in name:
            return name, peaks[dtype] * 1e12
    return None


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_calls(run: Callable[[], object], device: torch.device, iterations: int) -> Tuple[float, float]:
    """Median ``(wall seconds, process CPU seconds)`` per call over ``iterations`` calls.

    On a shared CPU the process CPU time (all this process's threads) is far less noisy than the wall time.
    """
    walls: List[float] = []
    cpus: List[float] = []
    for _ in range(iterations):
        _synchronize(device)
        wall, cpu = time.perf_counter(), time.process_time()
        run()
        _synchronize(device)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return statistics.median(walls), statistics.median(cpus)


def main(argv: Optional[List[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", nargs="+", default=["dust3r_vitl_224_linear"], help="registered backbone presets")
    parser.add_argument("--size", nargs="+", default=["224"], help="image sizes: 224 or HxW such as 384x512")
    parser.add_argument("--batch", type=int, default=1, help="pairs (view sets) per forward")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", choices=sorted(DTYPES), default="float32",
                        help="float32: plain; bfloat16 / float16: autocast (heads stay float32)")
    parser.add_argument("--iters", type=int, default=5, help="timed calls per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds (alternating with --official)")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (CPU)")
    parser.add_argument("--official", default=None, help="path to an official checkout to time alternately")
    args = parser.parse_args(argv)

    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = False  # report true fp32 unless autocast is asked for
    print(f"torch {torch.__version__}, device {device} ({torch.cuda.get_device_name(device) if device.type == 'cuda' else f'{torch.get_num_threads()} threads'}), "
          f"dtype {args.dtype}, batch {args.batch}")
    for preset in args.preset:
        for size in args.size:
            height, width = parse_size(size)
            flops = count_flops(preset, height, width)
            torch.manual_seed(0)
            model = geoadapt.create_backbone(preset).to(device).eval()
            images = INPUT_BUILDERS[model.family](args.batch, height, width, device)
            autocast = (torch.autocast(device.type, dtype=DTYPES[args.dtype]) if args.dtype != "float32"
                        else torch.autocast(device.type, enabled=False))

            def ours():
                with torch.inference_mode(), autocast:
                    return model(images)

            runners = {"geoadapt": ours}
            if args.official:
                run_official, to_points = OFFICIAL_RUNNERS[model.family](model, args.official)

                def official():
                    with torch.inference_mode(), autocast:
                        return run_official(images)

                runners["official"] = official
                difference = (ours().points.float() - to_points(official()).float()).abs().max().item()
                print(f"  max |geoadapt - official| on points: {difference:.3g}")
            for run in runners.values():
                for _ in range(args.warmup):
                    run()
            if device.type == "cuda":
                torch.cuda.reset_peak_memory_stats(device)
            walls = {name: [] for name in runners}
            cpus = {name: [] for name in runners}
            for _ in range(args.rounds):  # alternate, so machine load hits every implementation alike
                for name, run in runners.items():
                    wall, cpu = time_calls(run, device, args.iters)
                    walls[name].append(wall)
                    cpus[name].append(cpu)
            peak = torch.cuda.max_memory_allocated(device) / 2 ** 30 if device.type == "cuda" else None
            print(f"{preset} {height}x{width}: {flops / 1e9:.4g} GFLOP per item")
            known = gpu_peak(device, args.dtype)
            for name in runners:
                seconds = statistics.median(walls[name]) / args.batch
                cpu_seconds = statistics.median(cpus[name]) / args.batch
                line = (f"  {name:9s} {1 / seconds:8.3f} items/s  ({seconds * 1e3:.1f} ms wall, "
                        f"{cpu_seconds * 1e3:.1f} ms CPU per item; round medians "
                        f"{', '.join(f'{v * 1e3:.0f}' for v in walls[name])} ms wall per call)  "
                        f"{flops / seconds / 1e9:.1f} GFLOP/s")
                if known:
                    line += f"  {flops / seconds / known[1]:.1%} of {known[0]} peak"
                print(line)
            if peak is not None:
                print(f"  peak memory {peak:.2f} GiB (all runners)")
            if args.official:
                wall_ratio = statistics.median(walls["official"]) / statistics.median(walls["geoadapt"])
                cpu_ratio = statistics.median(cpus["official"]) / statistics.median(cpus["geoadapt"])
                print(f"  speed-up over official: {wall_ratio:.2f}x wall, {cpu_ratio:.2f}x CPU time")


if __name__ == "__main__":
    main()
