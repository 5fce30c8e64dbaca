"""Time one ColonAdapter training step, split into backbone passes, affiliation nets and losses.

Usage (CPU, tiny preset):
    python benchmarks/objective_cost.py --preset dust3r_tiny --size 64 --batch 2 --steps 5 --threads 1
On a GPU (ViT-L at 224, batch 8), e.g.:
    python benchmarks/objective_cost.py --preset dust3r_vitl_512_dpt --size 224 --batch 8 --device cuda

The backbone's weights are random (the cost does not depend on them); the affiliation nets are the default
ResNet-18 ones unless ``--encoder`` names another timm model. Forward times are measured around each network's
call; "losses and warping" is the rest of the objective's forward. Backward and the optimiser step are timed per
phase as a whole. Times are medians over ``--steps`` steps after ``--warmup`` steps.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from typing import Callable, Dict, List

import torch

import geoadapt
from geoadapt.plugins.objectives import ColonAdapterObjective

from docs_block import add_write_docs_argument, written_to_docs
from measure import synchronize


def _timed(function: Callable, name: str, clock: Dict[str, float], device: torch.device) -> Callable:
    def wrapper(*args, **kwargs):
        synchronize(device)
        start = time.perf_counter()
        result = function(*args, **kwargs)
        synchronize(device)
        clock[name] += time.perf_counter() - start
        return result

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="dust3r_tiny")
    parser.add_argument("--size", type=int, default=64, help="square image side (multiple of the patch size)")
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--encoder", default="resnet18", help="timm encoder of the affiliation nets")
    parser.add_argument("--device", default="cpu")
    add_write_docs_argument(parser, "objective_cost")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)
        device = torch.device(args.device)
        torch.manual_seed(0)

        model = geoadapt.create_backbone(args.preset).to(device)
        encoder = {"encoder": {"encoder": args.encoder}}
        objective = ColonAdapterObjective(flow_net_options=encoder, appearance_net_options=encoder,
                                          pose_net_options=encoder).to(device)
        groups = objective.parameter_groups(model)
        optimisers = {phase: torch.optim.Adam(params, lr=1e-4) for phase, params in groups.items()}
        batch = {"images": torch.rand(args.batch, 3, 3, args.size, args.size, device=device),
                 "offsets": torch.tensor([-1, 0, 1])}

        clock: Dict[str, float] = defaultdict(float)
        model.forward_both_orders = _timed(model.forward_both_orders, "backbone (both orders)", clock, device)
        for name in ("flow_net", "appearance_net", "pose_net"):
            net = getattr(objective, name)
            net.forward = _timed(net.forward, name.replace("_", " "), clock, device)

        records: List[Dict[str, float]] = []
        for step in range(args.warmup + args.steps):
            clock.clear()
            row: Dict[str, float] = {}
            for phase in objective.phases:
                nets_before = dict(clock)
                synchronize(device)
                start = time.perf_counter()
                loss, _ = objective(batch, model, phase)
                synchronize(device)
                forward_time = time.perf_counter() - start
                in_nets = sum(clock[k] - nets_before.get(k, 0.0) for k in clock)
                for key in clock:
                    row[f"{phase}: {key} forward"] = clock[key] - nets_before.get(key, 0.0)
                row[f"{phase}: losses and warping forward"] = forward_time - in_nets
                start = time.perf_counter()
                optimisers[phase].zero_grad(set_to_none=True)
                loss.backward()
                optimisers[phase].step()
                synchronize(device)
                row[f"{phase}: backward + optimiser step"] = time.perf_counter() - start
            if step >= args.warmup:
                records.append(row)

        keys = [k for k in records[0] if any(r[k] > 0 for r in records)]
        medians = {k: statistics.median(r[k] for r in records) for k in keys}
        total = statistics.median(sum(r.values()) for r in records)
        print(f"preset {args.preset}, {args.size}x{args.size}, batch {args.batch}, affiliation encoder {args.encoder}, "
              f"device {device}, threads {args.threads}, median of {args.steps} steps")
        print(f"| part | ms per step | share |\n|---|---:|---:|")
        for key in keys:
            print(f"| {key} | {1000 * medians[key]:.1f} | {100 * medians[key] / total:.0f} % |")
        print(f"| **total step** | **{1000 * total:.1f}** | 100 % |")


if __name__ == "__main__":
    main()
