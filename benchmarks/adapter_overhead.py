"""What the adapters cost: FLOPs, forward time and parameters of a backbone with LoRA and / or the DRM.

Examples::

    python benchmarks/adapter_overhead.py --preset dust3r_vitl_224_linear --size 224            # FLOPs + params
    python benchmarks/adapter_overhead.py --preset dust3r_vitl_224_linear --size 224 --time 3   # + CPU timing
    python benchmarks/adapter_overhead.py --preset vggt_1b --size 518 --views 2

Variants: base; +LoRA (unmerged and merged); +DRM; +LoRA+DRM (unmerged and merged). LoRA is ColonAdapter's
(``colonadapter`` targets, rank 16), the DRM ``attach_drm(layers=...)`` with the ``zero_conv`` fusion.

FLOPs are counted per forward item (one pair for DUSt3R, one view set for VGGT) by ``torch.utils.flop_counter``
on the meta device (matrix products, convolutions, attention; elementwise work is not counted), so even ViT-L
costs no memory. The official DRM wiring is given for comparison, analytically from the same ResNet levels: its
1x1 and 3x3 convolutions run at each level's native resolution before pooling.

Timing (``--time N``): random weights on ``--device``; every variant is timed against the base model in
alternation (N rounds of base, variant), reporting the median ratio, so load on a shared machine affects both
alike. At most two models are alive at a time. Merged LoRA restores plain ``nn.Linear`` layers, which the script
checks structurally as well.
"""

from __future__ import annotations

import argparse
import copy
import logging
import statistics
import time
from typing import Dict, List, Optional, Tuple

import torch
from torch import nn

import geoadapt
from geoadapt.plugins.adapter_io import adapter_state_dict

from docs_block import add_write_docs_argument, written_to_docs
from measure import parse_size

VARIANTS = ("base", "lora", "lora merged", "drm", "lora+drm", "lora merged+drm")


def make_images(model, views: int, height: int, width: int, device) -> torch.Tensor:
    views = 2 if model.family == "dust3r" else views
    return torch.rand(1, views, 3, height, width, device=device)


def perturb_lora(model: nn.Module) -> None:
    """Give LoRA's B matrices non-zero values, so that merging really changes the weights (as after training)."""
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if ".lora_B." in name:
                parameter.normal_(0, 0.01)


def apply_variant(model, variant: str, layers: int):
    """Attach what ``variant`` names to ``model`` (in place)."""
    if "lora" in variant:
        geoadapt.attach_lora(model)
        perturb_lora(model)
    if "merged" in variant:
        geoadapt.merge_adapters(model)
    if "drm" in variant:
        geoadapt.attach_drm(model, layers=layers)
    return model


def count(preset: str, variant: str, layers: int, views: int, height: int, width: int) -> Dict[str, float]:
    """FLOPs and parameter counts of one variant, built on the meta device."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        model = apply_variant(geoadapt.create_backbone(preset), variant, layers).eval()
        images = make_images(model, views, height, width, "meta")
        counter = FlopCounterMode(display=False)
        with counter:  # not under no_grad: its module tracker then trips over VGGT's parameter-valued tokens
            model(images)
    adapters = adapter_state_dict(model) if variant != "base" else {}
    return {"flops": counter.get_total_flops(),
            "trainable": sum(p.numel() for p in model.parameters() if p.requires_grad) if variant != "base" else 0,
            "total": sum(p.numel() for p in model.parameters()),
            "adapter_file": sum(t.numel() for t in adapters.values()), "images": images.shape[1]}


def official_drm_flops(preset: str, layers: int, height: int, width: int) -> float:
    """FLOPs per image of the official DRM wiring (convolutions at native level resolution, then pooling)."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        model = geoadapt.attach_drm(geoadapt.create_backbone(preset), layers=layers)
        images = torch.rand(1, 3, height, width)
        counter = FlopCounterMode(display=False)
        with counter, torch.no_grad():
            levels = model.drm.encoder(images)
    dim = model.drm.levels[0].spatial[0].out_channels
    grid_h, grid_w = model.token_grid(height, width)
    convolutions = sum(2 * level.shape[-2] * level.shape[-1] * (level.shape[1] * dim + 9 * dim * dim)
                       for level in levels)
    zero_convs = 2 * len(model.drm.fusions) * grid_h * grid_w * dim * dim
    return counter.get_total_flops() + convolutions + zero_convs


def time_against_base(base, variant_model, images: torch.Tensor, rounds: int) -> Tuple[float, float]:
    """Median seconds of the variant's forward and median ratio to the base, timed alternately."""

    def seconds(model) -> float:
        start = time.perf_counter()
        model(images)
        if images.is_cuda:
            torch.cuda.synchronize()
        return time.perf_counter() - start

    with torch.no_grad():
        base(images), variant_model(images)  # warm-up
        pairs = [(seconds(base), seconds(variant_model)) for _ in range(rounds)]
    return statistics.median(v for _, v in pairs), statistics.median(v / b for b, v in pairs)


def same_module_types(a: nn.Module, b: nn.Module) -> bool:
    return [(n, type(m)) for n, m in a.named_modules()] == [(n, type(m)) for n, m in b.named_modules()]


def main(argv: Optional[List[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="dust3r_vitl_224_linear")
    parser.add_argument("--size", default="224", help="H or HxW")
    parser.add_argument("--views", type=int, default=2, help="views per item (VGGT; DUSt3R is always 2)")
    parser.add_argument("--layers", type=int, default=5, help="attach_drm(layers=...)")
    parser.add_argument("--time", type=int, default=0, metavar="ROUNDS", help="time each variant ROUNDS times")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS[1:]), choices=VARIANTS[1:],
                        help="variants to count and time besides the base (default: all)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    add_write_docs_argument(parser, "adapter_overhead")
    args = parser.parse_args(argv)
    with written_to_docs(args.write_docs):
        logging.disable(logging.WARNING)  # the random-init warning of attach_drm, once per variant
        torch.set_num_threads(args.threads)
        height, width = parse_size(args.size)

        variants = ("base", *args.variants)
        counts = {variant: count(args.preset, variant, args.layers, args.views, height, width) for variant in variants}
        base_flops = counts["base"]["flops"]
        images_per_item = counts["base"]["images"]

        timings: Dict[str, Tuple[float, float]] = {}
        if args.time:
            device = torch.device(args.device)
            torch.manual_seed(0)
            base = geoadapt.create_backbone(args.preset).to(device).eval()
            images = make_images(base, args.views, height, width, device)
            with torch.no_grad():
                base(images)
            timings["base"] = time_against_base(base, base, images, args.time)
            for variant in args.variants:
                model = apply_variant(copy.deepcopy(base), variant, args.layers).to(device).eval()
                if variant == "lora merged" and not same_module_types(model, base):
                    raise RuntimeError("merged LoRA left modules that differ from the base model's")
                timings[variant] = time_against_base(base, model, images, args.time)
                del model

        print(f"preset {args.preset}, {height}x{width}, DRM layers={args.layers}, FLOPs per forward item"
              + (f", time on {args.device} with {args.threads} thread(s), {args.time} alternating rounds" if args.time
                 else ""))
        header = f"{'variant':<18}{'GFLOPs':>10}{'x base':>8}{'trainable':>13}{'total':>14}{'adapter file':>14}"
        print(header + (f"{'s/forward':>11}{'x base time':>13}" if args.time else ""))
        for variant in variants:
            c = counts[variant]
            row = (f"{variant:<18}{c['flops'] / 1e9:>10.2f}{c['flops'] / base_flops:>8.3f}{c['trainable']:>13,}"
                   f"{c['total']:>14,}{c['adapter_file']:>14,}")
            if variant in timings:
                row += f"{timings[variant][0]:>11.3f}{timings[variant][1]:>13.3f}"
            print(row)
        if "drm" not in counts:
            return
        drm_extra = counts["drm"]["flops"] - base_flops
        official = official_drm_flops(args.preset, args.layers, height, width)
        print(f"DRM adds {drm_extra / 1e9:.2f} GFLOPs = {100 * drm_extra / base_flops:.1f}% of the base; the official "
              f"wiring would add {images_per_item * official / 1e9:.2f} GFLOPs = "
              f"{100 * images_per_item * official / base_flops:.1f}% ({images_per_item} images per item)")


if __name__ == "__main__":
    main()
