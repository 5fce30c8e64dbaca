"""The validation pass during training: the objective's losses and the depth metrics on a held-out split."""

from __future__ import annotations

import logging
import math
from itertools import islice
from typing import Any, Callable, Dict, List

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader

from ..eval.depth_protocol import MIN_DEPTH, image_depth_metrics
from ..eval.evaluate import dataset_depth_cap
from ..eval.metrics import DEPTH_METRIC_KEYS
from ..predict.pairs import view0_depth
from ..recipe.schema import RecipeConfig

__all__ = ["validate", "predict_depth", "depth_to_image", "validation_depth_cap"]

logger = logging.getLogger("geoadapt.train")


def predict_depth(model: nn.Module, batch: Dict[str, Any]) -> tuple:
    """Depth of the centre frame from the pair (t, t+1), as the paper's protocol takes it.

    Returns ``(pred [B, H, W], gt [B, H, W] or None)``: the z of view 0's point map (what ``geoadapt eval``
    measures, :func:`geoadapt.eval.depth_protocol.view0_depth`), resized to the ground truth's resolution.
    """
    offsets = batch["offsets"][0].tolist() if "offsets" in batch else list(range(batch["images"].shape[1]))
    centre = offsets.index(0) if 0 in offsets else 0
    later = [i for i, offset in enumerate(offsets) if offset > offsets[centre]]
    partner = later[0] if later else (centre + 1) % len(offsets)
    output = model(batch["images"][:, [centre, partner]])
    pred = view0_depth(output.points)
    gt = batch["depth"][:, centre] if "depth" in batch else None
    if gt is not None and pred.shape[-2:] != gt.shape[-2:]:
        pred = F.interpolate(pred[:, None], size=gt.shape[-2:], mode="bilinear", align_corners=False)[:, 0]
    return pred.float(), gt


def depth_to_image(depth: torch.Tensor) -> torch.Tensor:
    """``depth [B, H, W]`` -> ``[B, 1, H, W]`` inverse depth scaled to [0, 1] per image (near is bright)."""
    inverse = 1.0 / depth.clamp_min(1e-6)
    flat = inverse.flatten(1)
    low, high = flat.min(1).values[:, None, None], flat.max(1).values[:, None, None]
    return ((inverse - low) / (high - low).clamp_min(1e-12))[:, None]


def validation_depth_cap(recipe: RecipeConfig) -> float:
    """The depth cap validation uses: ``geoadapt eval``'s (``eval.max_depth``, else the data set's protocol cap)."""
    cap = recipe.eval.max_depth or dataset_depth_cap(recipe.data.name)
    return math.inf if cap is None else cap


def _image_metrics(pred: torch.Tensor, gt: torch.Tensor, cap: float) -> List[Dict[str, float]]:
    """Per-image metrics of a batch, exactly as the evaluation's depth protocol computes them."""
    rows = [image_depth_metrics(p.double(), g.double(), MIN_DEPTH, cap) for p, g in zip(pred.cpu(), gt.cpu())]
    return [{k: float(v) for k, v in row.items() if k in DEPTH_METRIC_KEYS} for row in rows if row is not None]


def validate(model: nn.Module, objective: nn.Module, dataset, recipe: RecipeConfig, device: torch.device,
             autocast: Callable[[], Any], *, writer=None, step: int = 0) -> Dict[str, float]:
    """Mean objective terms of every phase and mean depth metrics over ``eval.val_batches`` batches."""
    model.eval()
    objective.eval()
    loader = DataLoader(dataset, batch_size=recipe.train.batch_size, shuffle=False,
                        num_workers=recipe.data.num_workers)
    cap = validation_depth_cap(recipe)
    sums: Dict[str, float] = {}
    depth_rows: List[Dict[str, float]] = []
    batches = 0
    with torch.no_grad():
        for index, batch in enumerate(islice(loader, recipe.eval.val_batches)):
            batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            values: Dict[str, float] = {}
            with autocast():
                for phase in objective.phases:
                    loss, terms = objective(batch, model, phase)
                    values[f"{phase}/loss"] = float(loss)
                    values.update({f"{phase}/{k}": float(v) for k, v in terms.items()})
                pred, gt = predict_depth(model, batch)
            if gt is not None:
                depth_rows += _image_metrics(pred, gt, cap)
            if index == 0 and writer is not None and recipe.eval.image_batch:
                writer.add_images("val/predicted_depth", depth_to_image(pred[:recipe.eval.image_batch]), step)
                if gt is not None:
                    writer.add_images("val/ground_truth_depth", depth_to_image(gt[:recipe.eval.image_batch]), step)
            for name, value in values.items():
                sums[name] = sums.get(name, 0.0) + value
            batches += 1
    means = {name: value / max(batches, 1) for name, value in sums.items()}
    if depth_rows:  # a mean over images, as the evaluation's
        means.update({f"depth/{key}": sum(row[key] for row in depth_rows) / len(depth_rows) for key in depth_rows[0]})
    if writer is not None:
        for name, value in means.items():
            writer.add_scalar(f"val/{name}", value, step)
    return means
