"""Forward-pass speed of geoadapt backbones: items (pairs or view sets) and frames per second, peak memory, FLOPs.

Examples::

    python benchmarks/backbone_speed.py --preset dust3r_vitl_224_linear --size 224 --batch 1 --threads 1
    python benchmarks/backbone_speed.py --preset dust3r_vitl_512_dpt --size 384x512 --batch 16 \\
        --device cuda --dtype bfloat16
    # the same random weights in the official implementation, timed alternately in this process:
    python benchmarks/backbone_speed.py --preset dust3r_vitl_224_linear --size 224 --threads 1 \\
        --official /path/to/naver/dust3r
    # VGGT against the number of frames S (one forward = one view set of S frames):
    python benchmarks/backbone_speed.py --preset vggt_tiny --size 224 --frames 2 8 32 --iters 3 --rounds 1 --threads 1
    python benchmarks/backbone_speed.py --preset vggt_1b --size 518 --frames 2 8 32 --device cuda --dtype bfloat16
    python benchmarks/backbone_speed.py --flops-only --preset vggt_1b --size 518 --frames 2 8 32
    # π³ and MASt3R against their official code (yyfz/Pi3; naver/mast3r with its dust3r and croco submodules):
    python benchmarks/backbone_speed.py --preset pi3 --size 224 --frames 8 32 --official /path/to/Pi3
    python benchmarks/backbone_speed.py --preset mast3r_vitl_512_catmlpdpt_metric --size 384x512 \\
        --official /path/to/mast3r

Random weights are fine for timing. An item is one pair (DUSt3R, MASt3R: always S = 2 frames) or one view set of S
frames (VGGT, π³: ``--frames``). FLOPs of one item are counted from the operator shapes (``torch.utils.flop_counter`` on the
meta device, so even ``vggt_1b`` at 518 px costs no memory or compute: matrix products, convolutions and attention;
elementwise work is not counted). Peak memory is ``torch.cuda.max_memory_allocated`` on CUDA and, on CPU, the
process's peak resident set (Linux ``VmHWM``, reset before each configuration; it includes Python, torch and the
weights); "forward peak +N MiB" is what one call of each implementation adds to the memory in use before it. ``--dtype`` is the only autocast switch (VGGT's own ``amp_dtype`` is turned off; its heads stay float32).
To add a family, register an input builder in ``INPUT_BUILDERS`` and a meta-device forward in ``META_FORWARDS``
(and, optionally, a fixed frame count in ``FIXED_FRAMES`` and an official reference runner in ``OFFICIAL_RUNNERS``).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from typing import Callable, Dict, List, Optional, Tuple

import torch

import geoadapt

from docs_block import add_write_docs_argument, written_to_docs
from measure import parse_size, process_status_mib, synchronize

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


def view_stack(batch: int, frames: int, height: int, width: int, device: torch.device) -> torch.Tensor:
    """``[B, S, 3, H, W]`` views in [0, 1] (S = 2 for a DUSt3R pair)."""
    return torch.rand(batch, frames, 3, height, width, device=device)


# family -> input builder (batch, frames, H, W, device) -> the backbone's forward input
INPUT_BUILDERS: Dict[str, Callable[[int, int, int, int, torch.device], torch.Tensor]] = {
    "dust3r": view_stack, "vggt": view_stack, "pi3": view_stack, "mast3r": view_stack}

# family -> the forward without input checks (meta tensors hold no values to check), for counting FLOPs
META_FORWARDS: Dict[str, Callable[[torch.nn.Module, torch.Tensor], object]] = {
    "dust3r": lambda model, images: model._pass(images[:, 0], images[:, 1]),
    "vggt": lambda model, images: model._predict(images, None, None),
    "pi3": lambda model, images: model.forward_official(images),
    "mast3r": lambda model, images: model._pass(images[:, 0], images[:, 1]),
}

# families whose forward takes a fixed number of frames
FIXED_FRAMES = {"dust3r": 2, "mast3r": 2}

# family -> create_backbone options, so that --dtype alone decides autocast
MODEL_OPTIONS: Dict[str, dict] = {"vggt": {"amp_dtype": None}}


def _official_pair_model(model, model_class):
    """``model_class`` (the official ``AsymmetricCroCo3DStereo`` or ``AsymmetricMASt3R``) built as the official
    loader builds ``model``'s architecture, holding ``model``'s weights."""
    kwargs = dict(model.config)
    kwargs.update(patch_embed_cls="PatchEmbedDust3R", landscape_only=False)  # what the official loader builds
    for name in ("img_size", "depth_mode", "conf_mode", "desc_conf_mode"):
        if kwargs.get(name) is not None:
            kwargs[name] = tuple(kwargs[name])
    official = model_class(**kwargs).eval()
    official.load_state_dict(model.state_dict(), strict=True)
    return official.to(next(model.parameters()).device)


def dust3r_official_runner(model, checkout: str) -> Tuple[Callable[[torch.Tensor], object], Callable]:
    """The official ``AsymmetricCroCo3DStereo`` (from a naver/dust3r checkout with its croco submodule) holding
    ``model``'s weights: returns ``(run(images [B, 2, 3, H, W] in [0, 1]), to_points(result) -> [B, 2, H, W, 3])``."""
    sys.path.insert(0, checkout)
    from dust3r.model import AsymmetricCroCo3DStereo  # noqa: E402  (outside this repository, on purpose)

    return _pair_runner(_official_pair_model(model, AsymmetricCroCo3DStereo))


def mast3r_official_runner(model, checkout: str) -> Tuple[Callable[[torch.Tensor], object], Callable]:
    """The official ``AsymmetricMASt3R`` (a naver/mast3r checkout with its dust3r and croco submodules) holding
    ``model``'s weights; the same ``(run, to_points)`` as :func:`dust3r_official_runner`."""
    sys.path.insert(0, checkout)
    from mast3r.model import AsymmetricMASt3R  # noqa: E402  (outside this repository, on purpose)

    return _pair_runner(_official_pair_model(model, AsymmetricMASt3R))


def pi3_official_runner(model, checkout: str) -> Tuple[Callable[[torch.Tensor], object], Callable]:
    """The official ``Pi3()`` (a yyfz/Pi3 checkout; only the official size can be built) holding ``model``'s weights:
    ``run(images [B, N, 3, H, W])`` and ``to_points`` giving its points in view 0's camera frame, as geoadapt's."""
    sys.path.insert(0, checkout)
    from pi3.models.pi3 import Pi3  # noqa: E402  (outside this repository, on purpose)

    from geoadapt.backbones.pi3 import PI3_CONFIG, relative_to_first_view

    if model.config != PI3_CONFIG:
        raise ValueError("the official Pi3 class builds only the official size: benchmark the 'pi3' preset")
    official = Pi3().eval()
    official.load_state_dict(model.state_dict(), strict=True)
    official.to(next(model.parameters()).device)

    def to_points(result):
        return relative_to_first_view(result["camera_poses"], result["local_points"])[1]

    return official, to_points


def _pair_runner(official) -> Tuple[Callable[[torch.Tensor], object], Callable]:

    def run(images):
        batch, _, _, height, width = images.shape
        shape = torch.tensor([[height, width]] * batch, dtype=torch.int32, device=images.device)
        views = [dict(img=(images[:, v] - 0.5) / 0.5, true_shape=shape, instance=[f"{v}_{i}" for i in range(batch)])
                 for v in (0, 1)]
        return official(*views)

    def to_points(result):
        return torch.stack((result[0]["pts3d"], result[1]["pts3d_in_other_view"]), dim=1)

    return run, to_points


OFFICIAL_RUNNERS = {"dust3r": dust3r_official_runner, "mast3r": mast3r_official_runner, "pi3": pi3_official_runner}


def count_flops(preset: str, frames: int, height: int, width: int) -> float:
    """FLOPs of one forward item (one pair for DUSt3R, one view set of ``frames`` for VGGT) on the meta device."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        # no parameter needing a gradient: FlopCounterMode's module tracker then registers no autograd hooks
        model = geoadapt.create_backbone(preset).requires_grad_(False)
        images = INPUT_BUILDERS[model.family](1, frames, height, width, torch.device("meta"))
        counter = FlopCounterMode(display=False)
        with counter, torch.no_grad():
            META_FORWARDS[model.family](model, images)
    return float(counter.get_total_flops())


def frames_of(family: str, requested: Optional[List[int]]) -> List[int]:
    """The frame counts S to measure for ``family``: its fixed count, or ``requested`` (default 2, 8, 32)."""
    if family in FIXED_FRAMES:
        fixed = FIXED_FRAMES[family]
        if requested and set(requested) != {fixed}:
            raise ValueError(f"--frames {' '.join(map(str, requested))}: the {family} family takes exactly "
                             f"{fixed} frames per item")
        return [fixed]
    return sorted(requested or [2, 8, 32])


def reset_peak_memory(device: torch.device) -> str:
    """Restart the peak-memory count; returns what :func:`peak_memory_mib` will then cover."""
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        return "CUDA allocated"
    try:  # Linux: writing 5 to clear_refs resets the process's peak resident set (VmHWM)
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return "process peak resident set during these forwards"
    except OSError:
        return "process peak resident set since start"


def resident_memory_mib(device: torch.device) -> float:
    """Memory in use now: allocated CUDA memory, or the process's resident set (CPU), in MiB."""
    if device.type == "cuda":
        return torch.cuda.memory_allocated(device) / 2 ** 20
    resident = process_status_mib("VmRSS")
    return float("nan") if resident is None else resident


def forward_memory_mib(run: Callable[[], object], device: torch.device) -> Tuple[float, object]:
    """``(peak memory one call of run adds to what is in use before it, in MiB; its result)``: activations, not
    weights."""
    reset_peak_memory(device)
    before = resident_memory_mib(device)
    result = run()
    return peak_memory_mib(device) - before, result


def peak_memory_mib(device: torch.device) -> float:
    """Peak allocated CUDA memory, or the process's peak resident set (CPU), in MiB."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2 ** 20
    peak = process_status_mib("VmHWM")
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 if peak is None else peak


def gpu_peak(device: torch.device, dtype: str) -> Optional[Tuple[str, float]]:
    if device.type != "cuda":
        return None
    name = torch.cuda.get_device_name(device)
    for key, peaks in GPU_PEAK_TFLOPS.items():  # ordered from specific to generic
        if key in name:
            return name, peaks[dtype] * 1e12
    return None


def time_calls(run: Callable[[], object], device: torch.device, iterations: int) -> Tuple[float, float]:
    """Median ``(wall seconds, process CPU seconds)`` per call over ``iterations`` calls.

    On a shared CPU the process CPU time (all this process's threads) is far less noisy than the wall time.
    """
    walls: List[float] = []
    cpus: List[float] = []
    for _ in range(iterations):
        synchronize(device)
        wall, cpu = time.perf_counter(), time.process_time()
        run()
        synchronize(device)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return statistics.median(walls), statistics.median(cpus)


def measure(model: torch.nn.Module, images: torch.Tensor, args: argparse.Namespace, device: torch.device,
            flops: float) -> None:
    """Time ``model(images)`` (and the official runner with ``--official``) and print the figures per item."""
    batch, frames = images.shape[:2]
    autocast = (torch.autocast(device.type, dtype=DTYPES[args.dtype]) if args.dtype != "float32"
                else torch.autocast(device.type, enabled=False))

    def ours():
        with torch.inference_mode(), autocast:
            return model(images)

    memory_kind = reset_peak_memory(device)
    runners = {"geoadapt": ours}
    if args.official:
        run_official, to_points = OFFICIAL_RUNNERS[model.family](model, args.official)

        def official():
            with torch.inference_mode(), autocast:
                return run_official(images)

        runners["official"] = official
    # The first call of each runner is its warm-up, measures the memory its forward adds, and gives the outputs.
    first = {name: forward_memory_mib(run, device) for name, run in runners.items()}
    forward_memory = {name: memory for name, (memory, _) in first.items()}
    if args.official:
        difference = (first["geoadapt"][1].points.float() - to_points(first["official"][1]).float()).abs().max()
        print(f"  max |geoadapt - official| on points: {difference.item():.3g}")
    for run in runners.values():
        for _ in range(args.warmup - 1):
            run()
    walls = {name: [] for name in runners}
    cpus = {name: [] for name in runners}
    for _ in range(args.rounds):  # alternate, so machine load hits every implementation alike
        for name, run in runners.items():
            wall, cpu = time_calls(run, device, args.iters)
            walls[name].append(wall)
            cpus[name].append(cpu)
    known = gpu_peak(device, args.dtype)
    for name in runners:
        seconds = statistics.median(walls[name]) / batch
        cpu_seconds = statistics.median(cpus[name]) / batch
        line = (f"  {name:9s} {1 / seconds:8.3f} items/s, {frames / seconds:.3g} frames/s  "
                f"({seconds * 1e3:.1f} ms wall, {cpu_seconds * 1e3:.1f} ms CPU per item; round medians "
                f"{', '.join(f'{v * 1e3:.0f}' for v in walls[name])} ms wall per call)  "
                f"{flops / seconds / 1e9:.1f} GFLOP/s")
        if known:
            line += f"  {flops / seconds / known[1]:.1%} of {known[0]} peak"
        print(line + f"  forward peak +{forward_memory[name]:.0f} MiB")
    print(f"  peak memory {peak_memory_mib(device):.0f} MiB ({memory_kind}; all runners)")
    if args.official:
        wall_ratio = statistics.median(walls["official"]) / statistics.median(walls["geoadapt"])
        cpu_ratio = statistics.median(cpus["official"]) / statistics.median(cpus["geoadapt"])
        print(f"  speed-up over official: {wall_ratio:.2f}x wall, {cpu_ratio:.2f}x CPU time")


def main(argv: Optional[List[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", nargs="+", default=["dust3r_vitl_224_linear"], help="registered backbone presets")
    parser.add_argument("--size", nargs="+", default=["224"], help="image sizes: 224 or HxW such as 384x512")
    parser.add_argument("--frames", nargs="+", type=int, default=None,
                        help="frames S per view set for multi-view families (default 2 8 32); DUSt3R takes 2")
    parser.add_argument("--batch", type=int, default=1, help="pairs (view sets) per forward")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", choices=sorted(DTYPES), default="float32",
                        help="float32: plain; bfloat16 / float16: autocast (heads stay float32)")
    parser.add_argument("--iters", type=int, default=5, help="timed calls per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds (alternating with --official)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls first (at least 1: it measures memory)")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (CPU)")
    parser.add_argument("--official", default=None, help="path to an official checkout to time alternately")
    parser.add_argument("--flops-only", action="store_true", help="only count FLOPs (meta device, any size)")
    add_write_docs_argument(parser, "backbone_speed")
    args = parser.parse_args(argv)
    with written_to_docs(args.write_docs):

        if args.threads:
            torch.set_num_threads(args.threads)
        device = torch.device(args.device)
        if device.type == "cuda":
            torch.backends.cuda.matmul.allow_tf32 = False  # report true fp32 unless autocast is asked for
        plans = []  # (preset, family, frame counts), all checked before any measurement
        for preset in args.preset:
            with torch.device("meta"):  # the family picks the inputs and options; meta costs no memory
                family = geoadapt.create_backbone(preset).family
            if args.official and family not in OFFICIAL_RUNNERS:
                parser.error(f"--official: no official runner for the {family} family of {preset!r} "
                             f"(known: {', '.join(sorted(OFFICIAL_RUNNERS))})")
            try:
                plans.append((preset, family, frames_of(family, args.frames)))
            except ValueError as error:
                parser.error(f"{error} ({preset!r})")
        print(f"torch {torch.__version__}, device {device} ({torch.cuda.get_device_name(device) if device.type == 'cuda' else f'{torch.get_num_threads()} threads'}), "
              f"dtype {args.dtype}, batch {args.batch}")
        for preset, family, frame_counts in plans:
            torch.manual_seed(0)
            model = (None if args.flops_only
                     else geoadapt.create_backbone(preset, **MODEL_OPTIONS.get(family, {})).to(device).eval())
            for size in args.size:
                height, width = parse_size(size)
                for frames in frame_counts:
                    flops = count_flops(preset, frames, height, width)
                    print(f"{preset} {height}x{width} S={frames}: {flops / 1e9:.4g} GFLOP per item "
                          f"({flops / 1e9 / frames:.4g} per frame)")
                    if model is not None:
                        measure(model, INPUT_BUILDERS[family](args.batch, frames, height, width, device), args, device,
                                flops)


if __name__ == "__main__":
    main()
