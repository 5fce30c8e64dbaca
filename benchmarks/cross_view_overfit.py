"""Can ``dust3r_mini`` put the second view in the first view's frame at all? Supervised overfitting on a few pairs.

``benchmarks/domain_gap.py`` finds that the bundled model predicts view 2 as if the camera had not moved. This
script trains the model (from the bundled weights, every parameter, ``conf_regr3d`` with the pretraining's alpha)
on a handful of held-out generic pairs only, and prints the cross-view check on those same pairs as it goes: if
the error in view 1's frame falls below the one in view 2's own frame, the architecture and the loss can express
the motion, and what the bundled model lacks is pretraining, not a capacity or a wiring of the cross-view path.

    geoadapt data synth-scenes runs/pretrain_data/scenes_heldout --scenes 40 --views 2 --size 128 --seed 100000
    python benchmarks/cross_view_overfit.py --scenes runs/pretrain_data/scenes_heldout --pairs 8 --steps 300
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import torch

import geoadapt
from geoadapt.eval.evaluate import open_eval_dataset
from geoadapt.plugins.objectives import SupervisedObjective

from docs_block import add_write_docs_argument, written_to_docs
from domain_gap import IN_FIRST_FRAME, IN_OWN_FRAME, cross_view_errors

PRETRAINING_ALPHA = 0.5  # recipes/pretrain_mini.yaml


def mean_cross_view_errors(model: torch.nn.Module, samples: Sequence[dict], images: torch.Tensor) -> Dict[str, float]:
    """:func:`cross_view_errors` averaged over ``samples``, whose ``images`` are stacked as ``[N, 2, 3, H, W]``."""
    was_training = model.training
    model.eval()
    with torch.no_grad():
        points = model(images).points
    model.train(was_training)
    errors = [cross_view_errors(points[index:index + 1], sample) for index, sample in enumerate(samples)]
    return {name: sum(error[name] for error in errors) / len(errors) for name in errors[0]}


def overfit_cross_view(model: torch.nn.Module, samples: Sequence[dict], steps: int, lr: float = 1e-4,
                       every: int = 50) -> List[Tuple[int, float, Dict[str, float]]]:
    """Train ``model`` on the one batch of ``samples`` for ``steps`` Adam steps.

    Returns:
        ``(step, view 2's training regr3d, mean cross-view errors)`` at step 0 (no training loss yet: NaN) and
        every ``every`` steps.
    """
    keys = ("images", "depth", "K", "world_from_cam")
    batch = {key: torch.stack([sample[key] for sample in samples]) for key in keys}
    objective = SupervisedObjective(alpha=PRETRAINING_ALPHA)
    optimiser = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    model.train()
    history = [(0, float("nan"), mean_cross_view_errors(model, samples, batch["images"]))]
    for step in range(1, steps + 1):
        loss, terms = objective(batch, model)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if step % every == 0 or step == steps:
            history.append((step, float(terms["regr3d_2"]), mean_cross_view_errors(model, samples, batch["images"])))
    return history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=Path, required=True, help="held-out synthetic_scenes folder (pairs)")
    parser.add_argument("--pairs", type=int, default=8, help="how many pairs to overfit (the first ones)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--every", type=int, default=50)
    parser.add_argument("--pretrained", default="bundled", help="dust3r_mini weights to start from")
    add_write_docs_argument(parser, "cross_view_overfit")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(1)
        torch.manual_seed(0)
        dataset = open_eval_dataset("synthetic_scenes", str(args.scenes))
        samples = [dataset[index] for index in range(min(args.pairs, len(dataset)))]
        model = geoadapt.create_backbone("dust3r_mini", pretrained=args.pretrained)
        start = time.time()
        print("| step | view 2's training regr3d | regr3d in view 1's frame | regr3d in its own frame |")
        print("|---|---|---|---|")
        for step, loss, errors in overfit_cross_view(model, samples, args.steps, args.lr, args.every):
            trained = "-" if step == 0 else f"{loss:.4f}"
            print(f"| {step} | {trained} | {errors[IN_FIRST_FRAME]:.4f} | {errors[IN_OWN_FRAME]:.4f} |", flush=True)
        print(f"{args.steps} steps on {len(samples)} pairs in {time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
