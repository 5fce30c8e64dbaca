"""A clip's camera trajectory from a model, three ways: chained pair poses, global alignment of every pair, or
one multi-view pass (what the pose clip protocol of ``geoadapt eval`` compares).

Each takes the clip's frames ``images [N, 3, h, w]`` at the model's input size and returns ``world_from_cam
[N, 4, 4]`` (float64, CPU) with frame 0 as the world, in the model's own scale.
"""

from __future__ import annotations

from typing import Any, Dict

import torch

from ..recon import PairEdge, global_align
from .chaining import chain_trajectory
from .windows import both_order_views

__all__ = ["AlignmentFailure", "TRAJECTORY_METHODS", "chain_trajectory", "global_trajectory", "multiview_trajectory"]


class AlignmentFailure(ValueError):
    """The global alignment of a clip found no answer (a disconnected graph from a degenerate model, say)."""


def global_trajectory(model, images: torch.Tensor, batch_size: int, align_options: Dict[str, Any]) -> torch.Tensor:
    """Every pair of the clip in both orders, globally aligned (:func:`geoadapt.recon.global_align` with
    ``align_options``); :class:`AlignmentFailure` where the alignment fails."""
    count = len(images)
    pairs = [(i, j) for i in range(count) for j in range(i + 1, count)]
    with torch.no_grad():
        edges = [PairEdge(i, j, points[0], points[1], conf[0], conf[1])
                 for i, j, points, conf in both_order_views(model, images, pairs, batch_size)]
    try:
        with torch.enable_grad():
            scene = global_align(edges, **align_options)
    except (ValueError, RuntimeError) as error:
        raise AlignmentFailure(f"global_align failed: {error}") from error
    return scene.world_from_cam.detach().double().cpu()


def multiview_trajectory(model, images: torch.Tensor) -> torch.Tensor:
    """One pass of a multi-view model on all the frames: its own ``world_from_cam``."""
    try:
        with torch.no_grad():
            output = model(images[None])
    except ValueError as error:  # a pair model refuses N views
        raise ValueError(f"clip method 'multiview' runs the model on all {len(images)} frames of a clip at once, "
                         f"which {type(model).__name__} refuses: {error}") from None
    if output.world_from_cam is None:
        raise ValueError(f"clip method 'multiview' needs a backbone that predicts poses for every view "
                         f"(GeometryOutput.world_from_cam: π³, VGGT); {type(model).__name__} gives none")
    return output.world_from_cam[0].detach().double().cpu()


TRAJECTORY_METHODS = {"chain": lambda model, images, options: chain_trajectory(
                          model, images, options["batch_size"], options["pose_method"]),
                      "global": lambda model, images, options: global_trajectory(
                          model, images, options["batch_size"], options["align_options"]),
                      "multiview": lambda model, images, options: multiview_trajectory(model, images)}
"""Clip trajectory methods by name: ``fn(model, images, options) -> world_from_cam``, ``options`` holding
``batch_size``, ``pose_method`` (of ``chain``) and ``align_options`` (of ``global``)."""
