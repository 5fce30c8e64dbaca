"""Does a model's colon depth show the lumen's far end? Depth in each frame's farthest part, zero-shot and adapted.

A whole-frame abs_rel hides it: a depth map that is flat but right near the walls scores well. Here, per frame
(pairs (t, t-1), every other t, median scaling over the whole frame as the depth protocol does, its depth cap), the
far part is the pixels whose true depth lies in the frame's top ``--far-quantile`` (default the top 10 %): the
lumen. Two figures of it:

- ``far_ratio``: the median of scaled predicted over true depth there (1 right, below 1 the lumen shown too near;
  a constant depth scores the frame's median over the far depth);
- ``contrast``: the far part's median depth over the whole frame's, predicted against true (1 is a flat map).

``--figure PNG`` draws ``--frames`` frames of the first sequence: input, truth, then each model, on the truth's
colour scale::

    python benchmarks/lumen_depth.py --colon runs/colon_test --runs runs/align8/full/run [--figure FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import torch

from docs_block import add_write_docs_argument, written_to_docs
from measure import colon_pairs, model_depth

FAR_QUANTILE = 0.9


def far_region_scores(pred: np.ndarray, gt: np.ndarray, cap: Optional[float] = None,
                      far_quantile: float = FAR_QUANTILE) -> Dict[str, float]:
    """Scores of one frame's depth ``pred [H, W]`` against ``gt [H, W]`` (0 = no depth) in its far part.

    Returns:
        ``{"abs_rel", "far_abs_rel", "far_ratio", "contrast", "true_contrast"}``: abs_rel over the frame and over
        its far part after median scaling over the frame, the far part's median ratio of scaled over true depth, and
        the far part's median depth over the frame's, predicted and true.
    """
    valid = gt > 0
    if cap is not None:
        valid &= gt <= cap
    if valid.sum() < 2:
        raise ValueError(f"a frame needs at least 2 pixels of true depth (0 < depth <= {cap}); it has {valid.sum()}")
    truth, scaled = gt[valid], pred[valid] * np.median(gt[valid]) / np.median(pred[valid])
    far = truth >= np.quantile(truth, far_quantile)
    return {"abs_rel": float(np.mean(np.abs(scaled - truth) / truth)),
            "far_abs_rel": float(np.mean(np.abs(scaled[far] - truth[far]) / truth[far])),
            "far_ratio": float(np.median(scaled[far] / truth[far])),
            "contrast": float(np.median(scaled[far]) / np.median(scaled)),
            "true_contrast": float(np.median(truth[far]) / np.median(truth))}


def score_models(models: Dict[str, torch.nn.Module], pairs: List, cap: Optional[float],
                 far_quantile: float = FAR_QUANTILE) -> Dict[str, Dict[str, float]]:
    """Mean :func:`far_region_scores` over ``pairs`` of every model, and of a constant depth (``"constant depth"``)."""
    scores: Dict[str, List[Dict[str, float]]] = {name: [] for name in [*models, "constant depth"]}
    for _, _, images, gt in pairs:
        for name, model in models.items():
            scores[name].append(far_region_scores(model_depth(model, images), gt, cap, far_quantile))
        scores["constant depth"].append(far_region_scores(np.ones_like(gt), gt, cap, far_quantile))
    return {name: {key: float(np.mean([row[key] for row in rows])) for key in rows[0]}
            for name, rows in scores.items()}


def draw(path: Path, models: Dict[str, torch.nn.Module], pairs: List, count: int) -> None:
    """``count`` frames spread over the first sequence of ``pairs``: input, truth, each model (median-scaled)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = [pair for pair in pairs if pair[0] == pairs[0][0]]
    picks = [first[round(i * (len(first) - 1) / max(count - 1, 1))] for i in range(count)]
    columns = 2 + len(models)
    figure, axes = plt.subplots(count, columns, figsize=(2.4 * columns, 2.4 * count), squeeze=False)
    for row, (sequence, frame, images, gt) in enumerate(picks):
        valid = gt > 0
        low, high = float(gt[valid].min()), float(gt[valid].max())
        predicted = [model_depth(model, images) for model in models.values()]
        maps = [gt] + [depth * np.median(gt[valid]) / np.median(depth[valid]) for depth in predicted]
        axes[row, 0].imshow(images[0].permute(1, 2, 0).clamp(0, 1).numpy())
        axes[row, 0].set_title(f"{sequence} frame {frame}", fontsize=8)
        for column, (depth, title) in enumerate(zip(maps, ["ground truth", *models]), start=1):
            shown = axes[row, column].imshow(depth, cmap="magma_r", vmin=low, vmax=high)
            if row == 0:
                axes[row, column].set_title(title, fontsize=8)
    for axis in axes.ravel():
        axis.axis("off")
    figure.colorbar(shown, ax=list(axes.ravel()), fraction=0.015, label="depth (mm)")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(figure)


def run_label(run: Path) -> str:
    """A run's name in the tables: ``runs/align8/full/run`` -> ``align8/full``."""
    parts = run.parts[:-1] if run.name == "run" else run.parts
    return "/".join(parts[-2:])


def main() -> None:
    from geoadapt import create_backbone, load_run
    from geoadapt.eval.evaluate import dataset_depth_cap

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--colon", type=Path, required=True, help="synthetic colon sequences (SimCol3D layout)")
    parser.add_argument("--split", default="all", help="sequences to score, comma-separated (default: all)")
    parser.add_argument("--runs", nargs="*", default=[], type=Path, help="adapted training runs to score")
    parser.add_argument("--pretrained", default="bundled", help="weights of the zero-shot dust3r_mini")
    parser.add_argument("--far-quantile", type=float, default=FAR_QUANTILE)
    parser.add_argument("--figure", type=Path, help="write a figure of a few frames here")
    parser.add_argument("--frames", type=int, default=3, help="frames in the figure")
    add_write_docs_argument(parser, "lumen_depth")
    args = parser.parse_args()
    torch.manual_seed(0)
    models = {"zero-shot": create_backbone("dust3r_mini", pretrained=args.pretrained).eval()}
    models.update({run_label(run): load_run(run, device="cpu") for run in args.runs})
    pairs = list(colon_pairs(args.colon, "all" if args.split == "all" else args.split.split(",")))
    scores = score_models(models, pairs, dataset_depth_cap("simcol3d"), args.far_quantile)
    keys = ("abs_rel", "far_abs_rel", "far_ratio", "contrast")
    true_contrast = scores["constant depth"]["true_contrast"]
    with written_to_docs(args.write_docs):
        sequences = "every sequence" if args.split == "all" else args.split
        print(f"{len(pairs)} pairs of {sequences}; far part: the top {100 * (1 - args.far_quantile):.0f} % of each "
              f"frame's true depth, whose median is {true_contrast:.2f} times the frame's.\n")
        print("| model | " + " | ".join(keys) + " |")
        print("|---|" + "---|" * len(keys))
        for name, row in scores.items():
            print(f"| {name} | " + " | ".join(f"{row[key]:.4f}" for key in keys) + " |")
    if args.figure:
        draw(args.figure, models, pairs, args.frames)
    print(json.dumps(scores, indent=2))


if __name__ == "__main__":
    main()
