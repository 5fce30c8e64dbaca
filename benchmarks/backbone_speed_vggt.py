"""Speed, peak memory and FLOPs of VGGT backbones against the number of frames S.

Frames per second and peak memory of ``model(images)`` (cameras, depth and point maps; no tracking) for each
preset and S, plus FLOPs counted analytically from the operator shapes (``torch.utils.flop_counter`` on the
``meta`` device, so even ``vggt_1b`` at 518 px costs no memory or compute).

Examples::

    python benchmarks/backbone_speed_vggt.py                                  # CPU: vggt_tiny at 224 px
    python benchmarks/backbone_speed_vggt.py --device cuda --presets vggt_1b --size 518 --dtype bfloat16
    python benchmarks/backbone_speed_vggt.py --flops-only --presets vggt_1b --size 518

On CUDA peak memory is ``torch.cuda.max_memory_allocated``; on CPU it is the process's peak resident set
during the timed forwards (Linux ``VmHWM``, reset before each S; it includes the Python process and weights).
"""

from __future__ import annotations

import argparse
import resource
import time
from typing import Optional

import torch
from torch.utils.flop_counter import FlopCounterMode

import geoadapt


def count_flops(preset: str, frames: int, height: int, width: int) -> int:
    """FLOPs of one forward at ``[1, frames, 3, height, width]``, from operator shapes on the meta device."""
    with torch.device("meta"):
        model = geoadapt.create_backbone(preset).requires_grad_(False)
        images = torch.full((1, frames, 3, height, width), 0.5)
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        model._predict(images, None, None)  # meta tensors hold no values for the input checks
    return counter.get_total_flops()


def _reset_peak_memory(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        return
    try:  # Linux: writing 5 to clear_refs resets the process's peak resident set (VmHWM)
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
    except OSError:
        pass


def _peak_memory_mib(device: torch.device) -> float:
    """Peak allocated CUDA memory, or the process's peak resident set since the last reset (CPU)."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2 ** 20
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def time_forward(model: torch.nn.Module, frames: int, height: int, width: int, device: torch.device,
                 repeats: int, warmup: int) -> float:
    """Median seconds of one forward of ``[1, frames, 3, height, width]``."""
    images = torch.rand(1, frames, 3, height, width, device=device)
    durations = []
    with torch.no_grad():
        for step in range(warmup + repeats):
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            start = time.perf_counter()
            model(images)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            if step >= warmup:
                durations.append(time.perf_counter() - start)
    return sorted(durations)[len(durations) // 2]


def main(argv: Optional[list] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["vggt_tiny"], help="registered VGGT presets")
    parser.add_argument("--frames", nargs="+", type=int, default=[2, 8, 32], help="numbers of frames S")
    parser.add_argument("--size", type=int, default=None, help="square side in px (default: 518 on CUDA, 224 on CPU)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--dtype", default="bfloat16", choices=["bfloat16", "float16", "float32"],
                        help="aggregator autocast dtype on CUDA (float32: none); heads always run in float32")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="CPU threads (be polite on shared machines)")
    parser.add_argument("--flops-only", action="store_true", help="only count FLOPs (meta device, any size)")
    args = parser.parse_args(argv)

    device = torch.device(args.device)
    torch.set_num_threads(args.threads)
    size = args.size or (518 if device.type == "cuda" else 224)
    amp = None if args.dtype == "float32" else args.dtype
    print(f"# device={device} size={size}x{size} aggregator_dtype={args.dtype if device.type == 'cuda' else 'float32'}"
          f" threads={args.threads} torch={torch.__version__}")
    print("| preset | S | GFLOPs | GFLOPs/frame | s/forward | frames/s | peak MiB |")
    print("|---|---|---|---|---|---|---|")
    for preset in args.presets:
        model = None
        if not args.flops_only:
            model = geoadapt.create_backbone(preset, amp_dtype=amp).to(device)
        for frames in sorted(args.frames):
            flops = count_flops(preset, frames, size, size)
            row = f"| {preset} | {frames} | {flops / 1e9:.1f} | {flops / 1e9 / frames:.1f} |"
            if model is None:
                print(row + " - | - | - |")
                continue
            _reset_peak_memory(device)
            seconds = time_forward(model, frames, size, size, device, args.repeats, args.warmup)
            print(row + f" {seconds:.3f} | {frames / seconds:.3g} | {_peak_memory_mib(device):.0f} |")


if __name__ == "__main__":
    main()
