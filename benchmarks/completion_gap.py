"""Does a cross-view completion (CroCo) stage teach the model to use the second view? Scores a
``pretrain_mini_croco`` checkpoint on held-out pairs: the completion error of view 1's hidden patches when view 2 is
its true partner, an image of another scene, or a grey image (no information). A model that matches the views does
clearly better with the true partner than with the other two; one that only inpaints from view 1's few visible
patches scores the three alike.

    geoadapt data synth-scenes runs/pretrain_data/scenes_heldout --scenes 40 --views 2 --size 128 --seed 100000
    python benchmarks/completion_gap.py runs/pretrain_croco/checkpoint.pt --scenes runs/pretrain_data/scenes_heldout
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Dict

import torch

import geoadapt
from geoadapt.eval.evaluate import open_eval_dataset
from geoadapt.plugins.objectives import CrossViewCompletion
from geoadapt.train.checkpoint import load_checkpoint
from geoadapt.weights import load_strict

from docs_block import add_write_docs_argument, written_to_docs

PARTNERS = ("true partner", "another scene", "grey image")


def partner_images(images: torch.Tensor) -> Dict[str, torch.Tensor]:
    """``images [N, 2, 3, H, W]`` -> the pairs with each kind of second view (``another scene``: the next pair's)."""
    first, second = images[:, :1], images[:, 1:]
    return {"true partner": images,
            "another scene": torch.cat((first, second.roll(1, dims=0)), 1),
            "grey image": torch.cat((first, torch.full_like(second, 0.5)), 1)}


def completion_errors(model: torch.nn.Module, objective: CrossViewCompletion, images: torch.Tensor,
                      seed: int = 0) -> Dict[str, float]:
    """The completion error for each kind of partner of :func:`partner_images`, with the same masks for all."""
    errors = {}
    with torch.no_grad():
        for name, pairs in partner_images(images).items():
            torch.manual_seed(seed)
            errors[name] = float(objective({"images": pairs}, model)[0])
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path, help="checkpoint.pt of a pretrain_mini_croco run")
    parser.add_argument("--scenes", type=Path, required=True, help="held-out synthetic_scenes folder (pairs)")
    parser.add_argument("--seeds", type=int, default=5, help="masks drawn per pair (default 5)")
    add_write_docs_argument(parser, "completion_gap")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        payload = load_checkpoint(args.checkpoint)
        recipe = payload["recipe"]
        model = geoadapt.create_backbone(recipe["backbone"]["name"], **recipe["backbone"]["config"]).eval()
        load_strict(model, payload["model"], source=str(args.checkpoint))
        options = {k: v for k, v in recipe["objective"].items() if k != "name"}
        objective = CrossViewCompletion(**options)
        objective.load_state_dict(payload["objective"])
        dataset = open_eval_dataset("synthetic_scenes", str(args.scenes))
        images = torch.stack([dataset[i]["images"] for i in range(len(dataset))])
        totals = dict.fromkeys(PARTNERS, 0.0)
        for seed in range(args.seeds):
            for name, value in completion_errors(model, objective, images, seed).items():
                totals[name] += value / args.seeds
        print(f"{args.checkpoint} (step {payload['step']}), {len(dataset)} held-out pairs, {args.seeds} masks each")
        print("| second view | completion error (hidden patches, per-patch normalised MSE) |\n|---|---|")
        for name, value in totals.items():
            print(f"| {name} | {value:.4f} |")
        print(json.dumps(totals))


if __name__ == "__main__":
    main()
