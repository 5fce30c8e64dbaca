"""Brightness as a depth cue: how the pretraining scenes tie brightness to distance, and whether a model relies on it.

Two checks, both on held-out data:

1. On generic scenes walked along (corridors and tunnels), the rank correlation between a pixel's brightness and
   its depth, per view, then its mean and how often it is positive (a lamp always ahead makes far surfaces brighter).
2. On the synthetic colon, the model's zero-shot depth abs_rel (median-scaled) on the frames as they are and with
   their brightness inverted (``1 - image``), beside a constant depth. A model that scores better on inverted frames
   has learnt "far is bright", which the colon's light at the camera turns around::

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
from measure import colon_pairs

SCENE_SEEDS = range(300000, 300040)
SCENE_SIDE = 32


def _ranks(values: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(values))


def scene_brightness_depth_correlation(seeds=SCENE_SEEDS, side: int = SCENE_SIDE) -> Dict[str, float]:
    """Mean rank correlation of brightness with depth over the corridor and tunnel views of ``seeds``."""
    from geoadapt.data.synthetic import LAYOUTS, render_scene, sample_scene_params

    correlations = []
    for seed in seeds:
        if sample_scene_params(seed, layouts=LAYOUTS).layout == "room":
            continue
        scene = render_scene(seed, side, side, num_views=1, layouts=LAYOUTS)
        correlations.append(np.corrcoef(_ranks(scene.images[0].mean(-1).ravel()),
                                        _ranks(scene.depth[0].ravel()))[0, 1])
    correlations = np.array(correlations)
    return {"views": len(correlations), "mean_rank_correlation": float(correlations.mean()),
            "fraction_positive": float((correlations > 0).mean())}


def _abs_rel(pred: np.ndarray, gt: np.ndarray) -> float:
    valid = gt > 0
    scaled = pred[valid] * np.median(gt[valid]) / np.median(pred[valid])
    return float(np.mean(np.abs(scaled - gt[valid]) / gt[valid]))


def colon_inversion_check(colon: Path, pretrained: str = "bundled") -> Dict[str, float]:
    """abs_rel of the model's view-1 depth on pairs (t, t-1), every other t, as the frames are and inverted; and of
    a constant depth."""
    from geoadapt import create_backbone

    model = create_backbone("dust3r_mini", pretrained=pretrained).eval()
    errors: Dict[str, list] = {"as rendered": [], "brightness inverted": [], "constant depth": []}
    with torch.no_grad():
        for _, _, images, gt in colon_pairs(colon):
            for name, pair in (("as rendered", images), ("brightness inverted", 1 - images)):
                errors[name].append(_abs_rel(model(pair[None]).points[0, 0, ..., 2].numpy(), gt))
            errors["constant depth"].append(_abs_rel(np.ones_like(gt), gt))
    return {"pairs": len(errors["constant depth"]), **{name: float(np.mean(v)) for name, v in errors.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--colon", type=Path, required=True, help="synthetic colon sequences (SimCol3D layout)")
    parser.add_argument("--pretrained", nargs="+", default=["bundled"],
                        help="weights files of dust3r_mini to check, or 'bundled' (default)")
    add_write_docs_argument(parser, "brightness_cue")
    args = parser.parse_args()
    scenes = scene_brightness_depth_correlation()
    colon = {weights: colon_inversion_check(args.colon, weights) for weights in args.pretrained}
    with written_to_docs(args.write_docs):
        print(f"Generic corridors and tunnels ({scenes['views']} held-out views): rank correlation of brightness "
              f"with depth {scenes['mean_rank_correlation']:.3f}, positive in "
              f"{100 * scenes['fraction_positive']:.0f} % of the views.\n")
        names = ("as rendered", "brightness inverted", "constant depth")
        print("| colon zero-shot abs_rel of | " + " | ".join(names) + " | pairs |")
        print("|---|---|---|---|---|")
        for weights, row in colon.items():
            print(f"| {weights} | " + " | ".join(f"{row[name]:.4f}" for name in names) + f" | {row['pairs']} |")
    print(json.dumps({"scenes": scenes, "colon": colon}, indent=2))


if __name__ == "__main__":
    main()
