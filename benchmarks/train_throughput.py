"""Training throughput of a recipe: optimiser steps per second, peak memory and (with --flops) model FLOPs.

Every step runs all phases of the objective (the flow warm-up stage is switched off so each timed step is a
full one). Data: the recipe's own, or, for the synthetic-colon recipes when GEOADAPT_SYNTH_COLON_ROOT is unset,
a small synthetic colon set rendered at the recipe's size into a temporary folder.

    python benchmarks/train_throughput.py                                   # colonadapter_tiny on CPU, 1 thread
    python benchmarks/train_throughput.py --recipe colonadapter --device cuda --flops \
        backbone.pretrained=null train.batch_size=8                         # ViT-L/224, bf16 autocast, random weights

On CPU it also reports the process's CPU seconds per step (wall time on a shared machine includes waiting).
Peak memory: the process's peak resident set size on CPU (everything, Python and torch included), the peak of
torch.cuda.max_memory_allocated on CUDA. Model-FLOPs utilisation = counted FLOPs per step x steps/s / --peak-tflops.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import torch

import geoadapt
from geoadapt.train import Trainer

from docs_block import add_write_docs_argument, written_to_docs


def render_synthetic_colon(root: Path, size, frames: int) -> None:
    from geoadapt.data import write_simcol_sequence
    from geoadapt.data.synthetic import render_colon_sequence

    for seed, name in ((1, "S1"), (2, "S2"), (5, "S5")):
        sequence = render_colon_sequence(seed, frames, size[0], size[1])
        write_simcol_sequence(root / f"SyntheticColon_{name}", name, sequence.images, sequence.depth,
                              sequence.world_from_cam, sequence.K[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="recipe overrides key=value")
    parser.add_argument("--recipe", default="colonadapter_tiny")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=10, help="timed steps")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is polite on a shared machine)")
    parser.add_argument("--flops", action="store_true", help="count the FLOPs of one step (FlopCounterMode)")
    parser.add_argument("--peak-tflops", type=float, default=989.0,
                        help="the device's dense bf16 peak for the utilisation (H100 / H200 SXM: 989)")
    add_write_docs_argument(parser, "train_throughput")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)

        overrides = [f"train.device={args.device}", "train.warmup_stage=null", "train.val_every=0",
                     "data.val_split=null", f"train.steps={args.warmup + args.steps + 2}",
                     "train.checkpoint_every=1000000", "train.epochs=null", *args.overrides]
        recipe = geoadapt.load_recipe(args.recipe, overrides)
        with tempfile.TemporaryDirectory() as scratch:
            if recipe.unset_env.get("data.root") == "GEOADAPT_SYNTH_COLON_ROOT" or (
                    recipe.data.root is None and recipe.data.name == "simcol3d"):
                size = recipe.data.options.get("size", [64, 64])
                frames = max(6, (args.warmup + args.steps + 2) * recipe.train.batch_size // 2 + 3)
                render_synthetic_colon(Path(scratch) / "colon", size, frames)
                recipe = geoadapt.load_recipe(args.recipe, [*overrides, f"data.root={Path(scratch) / 'colon'}",
                                                            "data.split=[S1, S2]"])
            trainer = Trainer(recipe, Path(scratch) / "run", progress=False)
            cuda = trainer.device.type == "cuda"
            for _ in range(args.warmup):
                trainer.train_step()
            if cuda:
                torch.cuda.synchronize()
                torch.cuda.reset_peak_memory_stats()
            start, cpu_start = time.perf_counter(), time.process_time()
            for _ in range(args.steps):
                trainer.train_step()
            if cuda:
                torch.cuda.synchronize()
            elapsed, cpu_elapsed = time.perf_counter() - start, time.process_time() - cpu_start
            flops = None
            if args.flops:
                from torch.utils.flop_counter import FlopCounterMode

                counter = FlopCounterMode(display=False)
                with counter:
                    trainer.train_step()
                flops = counter.get_total_flops()
        steps_per_second = args.steps / elapsed
        result = {
            "recipe": args.recipe,
            "device": torch.cuda.get_device_name() if cuda else f"cpu ({args.threads} thread(s))",
            "batch_size": recipe.train.batch_size, "size": recipe.data.options.get("size"),
            "phases": list(trainer.phases), "steps": args.steps, "steps_per_second": round(steps_per_second, 4),
            "seconds_per_step": round(1 / steps_per_second, 3),
            # CPU time of this process per step: on a shared machine the wall time also counts the waiting.
            "cpu_seconds_per_step": round(cpu_elapsed / args.steps, 3),
            "peak_memory_mb": round((torch.cuda.max_memory_allocated() if cuda else
                                     resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024) / 2**20, 1),
            "trainable_parameters": trainer.report.adapter_trainable + trainer.report.base_trainable
            + trainer.report.objective_trainable,
        }
        if flops is not None:
            result["gflops_per_step"] = round(flops / 1e9, 2)
            if cuda:
                result["model_flops_utilisation"] = round(flops * steps_per_second / (args.peak_tflops * 1e12), 4)
        print(json.dumps(result))


if __name__ == "__main__":
    main()
