"""Brightness as a depth cue: how the pretraining scenes tie brightness to distance, and whether a model relies on it.

Three checks, all on held-out data:

1. On generic scenes of each layout, the rank correlation between a pixel's brightness and its depth, per view,
   then its mean and how often it is positive (a lamp always ahead makes far surfaces brighter).
2. On generic tunnels, the model's depth abs_rel (median-scaled) on the quarter of the pairs whose first view is
   darkest where it is deepest (the most negative rank correlation, as in the colon) and on the other pairs, beside
   a constant depth: whether the model reads a dark far end as near in its own domain.
3. On the synthetic colon, the model's zero-shot depth abs_rel on the frames as they are and with their brightness
   inverted (``1 - image``), beside a constant depth. A model that scores better on inverted frames has learnt "far
   is bright", which the colon's light at the camera turns around::

    python benchmarks/brightness_cue.py --colon runs/colon_test [--pretrained FILE ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Dict

import numpy as np
import torch

from docs_block import add_write_docs_argument, written_to_docs
from measure import colon_pairs, model_depth

SCENE_SEEDS = range(300000, 300060)
SCENE_SIDE = 32
TUNNEL_SEEDS = range(600000, 600120)


def _ranks(values: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(values))


def brightness_depth_correlation(image: np.ndarray, depth: np.ndarray) -> float:
    """Rank correlation of a view's brightness (``image [H, W, 3]``) with its depth ``[H, W]`` where it has one."""
    valid = depth > 0
    return float(np.corrcoef(_ranks(image.mean(-1)[valid]), _ranks(depth[valid]))[0, 1])


def scene_brightness_depth_correlation(seeds=SCENE_SEEDS, side: int = SCENE_SIDE) -> Dict[str, Dict[str, float]]:
    """Per layout: the mean rank correlation of brightness with depth over the first views of ``seeds``, and how
    often it is positive."""
    from geoadapt.data.synthetic import LAYOUTS, render_scene

    correlations: Dict[str, list] = {layout: [] for layout in LAYOUTS}
    for seed in seeds:
        scene = render_scene(seed, side, side, num_views=1, layouts=LAYOUTS)
        correlations[scene.params["layout"]].append(brightness_depth_correlation(scene.images[0], scene.depth[0]))
    return {layout: {"views": len(values), "mean_rank_correlation": float(np.mean(values)),
                     "fraction_positive": float(np.mean(np.array(values) > 0))}
            for layout, values in correlations.items() if values}


def _abs_rel(pred: np.ndarray, gt: np.ndarray) -> float:
    valid = gt > 0
    scaled = pred[valid] * np.median(gt[valid]) / np.median(pred[valid])
    return float(np.mean(np.abs(scaled - gt[valid]) / gt[valid]))


def dark_far_end_check(model: torch.nn.Module, seeds=TUNNEL_SEEDS, side: int = 128) -> Dict[str, float]:
    """abs_rel of the model's view-1 depth on generic tunnel pairs, on the quarter whose first view has the most
    negative brightness-depth rank correlation (a dark far end) and on the rest; and of a constant depth on each."""
    from geoadapt.data.synthetic import render_scene

    rows = []
    for seed in seeds:
        scene = render_scene(seed, side, side, num_views=2, layouts=("tunnel",))
        images = torch.from_numpy(scene.images).permute(0, 3, 1, 2).float()
        gt = scene.depth[0]
        rows.append((brightness_depth_correlation(scene.images[0], gt), _abs_rel(model_depth(model, images), gt),
                     _abs_rel(np.ones_like(gt), gt)))
    rows.sort()
    quarter = max(1, len(rows) // 4)
    groups = {"dark far end": rows[:quarter], "other pairs": rows[quarter:]}
    result: Dict[str, float] = {"pairs": len(rows)}
    for name, group in groups.items():
        result[f"{name} correlation"] = float(np.mean([row[0] for row in group]))
        result[f"{name} abs_rel"] = float(np.mean([row[1] for row in group]))
        result[f"{name} constant"] = float(np.mean([row[2] for row in group]))
    return result


def colon_inversion_check(colon: Path, model: torch.nn.Module) -> Dict[str, float]:
    """abs_rel of the model's view-1 depth on pairs (t, t-1), every other t, as the frames are and inverted; and of
    a constant depth."""
    errors: Dict[str, list] = {"as rendered": [], "brightness inverted": [], "constant depth": []}
    for _, _, images, gt in colon_pairs(colon):
        for name, pair in (("as rendered", images), ("brightness inverted", 1 - images)):
            errors[name].append(_abs_rel(model_depth(model, pair), gt))
        errors["constant depth"].append(_abs_rel(np.ones_like(gt), gt))
    return {"pairs": len(errors["constant depth"]), **{name: float(np.mean(v)) for name, v in errors.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--colon", type=Path, required=True, help="synthetic colon sequences (SimCol3D layout)")
    parser.add_argument("--pretrained", nargs="+", default=["bundled"],
                        help="weights files of dust3r_mini to check, or 'bundled' (default)")
    add_write_docs_argument(parser, "brightness_cue")
    args = parser.parse_args()
    from geoadapt import create_backbone

    scenes = scene_brightness_depth_correlation()
    models = {weights: create_backbone("dust3r_mini", pretrained=weights).eval() for weights in args.pretrained}
    tunnels = {weights: dark_far_end_check(model) for weights, model in models.items()}
    colon = {weights: colon_inversion_check(args.colon, model) for weights, model in models.items()}
    with written_to_docs(args.write_docs):
        print("| generic layout | held-out views | rank correlation of brightness with depth | positive |")
        print("|---|---|---|---|")
        for layout, row in scenes.items():
            print(f"| {layout} | {row['views']} | {row['mean_rank_correlation']:.3f} | "
                  f"{100 * row['fraction_positive']:.0f} % |")
        print("\n| generic tunnels: abs_rel of | dark far end (model / constant) | other pairs (model / constant) "
              "| correlation (dark / other) | pairs |")
        print("|---|---|---|---|---|")
        for weights, row in tunnels.items():
            print(f"| {weights} | {row['dark far end abs_rel']:.4f} / {row['dark far end constant']:.4f} | "
                  f"{row['other pairs abs_rel']:.4f} / {row['other pairs constant']:.4f} | "
                  f"{row['dark far end correlation']:.3f} / {row['other pairs correlation']:.3f} | {row['pairs']} |")
        names = ("as rendered", "brightness inverted", "constant depth")
        print("\n| colon zero-shot abs_rel of | " + " | ".join(names) + " | pairs |")
        print("|---|---|---|---|---|")
        for weights, row in colon.items():
            print(f"| {weights} | " + " | ".join(f"{row[name]:.4f}" for name in names) + f" | {row['pairs']} |")
    print(json.dumps({"scenes": scenes, "tunnels": tunnels, "colon": colon}, indent=2))


if __name__ == "__main__":
    main()
