"""Cross-attention matching: supervise where a pair model's decoder tokens look in the other view.

DUSt3R's second decoder puts view 2's points in view 1's frame by fetching, through cross-attention, the view-1
tokens that show the same surface. Learning that match from the 3D regression alone is the slowest part of
pretraining a small model; with ground-truth depth and poses the true match of every token is known, so one head
of each cross-attention can be taught it directly (a dense signal: one target per token, not one pose per pair).
"""

from __future__ import annotations

import contextlib
from typing import Iterator, List, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from geoadapt.checks import check_shape
from geoadapt.geometry import project

from .common import Terms

__all__ = ["token_correspondences", "attention_matching_loss", "capture_cross_attention", "matching_terms"]


def token_correspondences(points: torch.Tensor, valid: torch.Tensor, other_depth: torch.Tensor, K_other: torch.Tensor,
                          patch_size: int, occlusion_tolerance: float = 0.05) -> Tuple[torch.Tensor, torch.Tensor]:
    """Where each token's pixels land among the other view's tokens.

    Args:
        points: ``[B, H, W, 3]`` the query view's true points in the *other* view's camera frame.
        valid: ``[B, H, W]`` where those points are known.
        other_depth: ``[B, H, W]`` the other view's true z-depth (0 or non-finite where unknown).
        K_other: ``[B, 3, 3]`` the other view's intrinsics.
        patch_size: token side in pixels (H and W are multiples of it).
        occlusion_tolerance: a landing pixel is visible when its depth is within this fraction of the point's z.

    Returns:
        ``(targets [B, N, M], coverage [B, N])``: per query token, the share of its visible pixels that land in
        each other-view token (rows sum to 1, or 0 without any), and the fraction of its pixels that are visible.
    """
    dims = check_shape(points, "points", "B H W 3")
    check_shape(valid, "valid", "B H W", dims)
    check_shape(other_depth, "other_depth", "B H W", dims)
    batch, height, width = dims["B"], dims["H"], dims["W"]
    uv, z = project(points, K_other)
    column, row = uv[..., 0].round(), uv[..., 1].round()
    inside = valid & (z > 0) & (column >= 0) & (column < width) & (row >= 0) & (row < height)
    column = torch.where(inside, column, torch.zeros_like(column)).long()
    row = torch.where(inside, row, torch.zeros_like(row)).long()
    landed = other_depth.flatten(1).gather(1, (row * width + column).flatten(1)).view(batch, height, width)
    visible = inside & torch.isfinite(landed) & (landed > 0) & ((landed - z).abs() <= occlusion_tolerance * z)
    grid_w = width // patch_size
    tokens = (height // patch_size) * grid_w
    rows = torch.arange(height, device=points.device)[:, None] // patch_size
    columns = torch.arange(width, device=points.device)[None] // patch_size
    query_token = (rows * grid_w + columns).expand(batch, height, width)
    key_token = (row // patch_size) * grid_w + column // patch_size
    targets = torch.zeros(batch, tokens * tokens, device=points.device, dtype=points.dtype)
    targets.scatter_add_(1, (query_token * tokens + key_token).flatten(1), visible.flatten(1).to(points.dtype))
    targets = targets.view(batch, tokens, tokens)
    hits = targets.sum(-1)
    return targets / hits.clamp(min=1)[..., None], hits / patch_size ** 2


def attention_matching_loss(logits: torch.Tensor, targets: torch.Tensor, coverage: torch.Tensor,
                            min_coverage: float = 0.25) -> Tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy of attention scores against true token correspondences, and how often the top score is right.

    Args:
        logits: ``[B, N, M]`` one head's attention scores; targets ``[B, N, M]`` and coverage ``[B, N]`` from
            :func:`token_correspondences`.
        min_coverage: query tokens with a smaller visible fraction are left out (their match is unreliable).

    Returns:
        ``(loss, accuracy)``: the mean cross-entropy over kept tokens (0 when none) and the fraction of kept
        tokens whose highest score falls on a token that their pixels land in.
    """
    check_shape(targets, "targets", "B N M", check_shape(logits, "logits", "B N M"))
    kept = coverage >= min_coverage
    cross_entropy = -(targets * F.log_softmax(logits.float(), dim=-1)).sum(-1)
    count = kept.sum().clamp(min=1)
    loss = torch.where(kept, cross_entropy, torch.zeros_like(cross_entropy)).sum() / count
    hit = targets.gather(-1, logits.argmax(-1, keepdim=True))[..., 0] > 0
    return loss, (hit & kept).sum().float().detach() / count


@contextlib.contextmanager
def capture_cross_attention(decoders: List[nn.ModuleList]) -> Iterator[List[List[tuple]]]:
    """Record the inputs of every decoder block's ``cross_attn`` while the model runs.

    Yields one list per decoder; after the forward pass each holds, per block, ``(module, args)`` where ``args``
    are ``(query, context, query_grid, context_grid)``, ready for ``module.attention_logits(*args)``.
    """
    records: List[List[tuple]] = [[] for _ in decoders]
    handles = []
    for store, blocks in zip(records, decoders):
        for block in blocks:
            handles.append(block.cross_attn.register_forward_hook(
                lambda module, args, output, store=store: store.append((module, args))))
    try:
        yield records
    finally:
        for handle in handles:
            handle.remove()


def matching_terms(records: List[List[tuple]], targets: List[Tuple[torch.Tensor, torch.Tensor]],
                   head: int = 0) -> Tuple[torch.Tensor, Terms]:
    """The matching loss of ``head`` averaged over every recorded block of every decoder.

    ``targets[d]`` are :func:`token_correspondences` of decoder d's query view into its context view.
    """
    losses, accuracies = [], []
    for store, (target, coverage) in zip(records, targets):
        for module, args in store:
            loss, accuracy = attention_matching_loss(module.attention_logits(*args)[:, head], target, coverage)
            losses.append(loss)
            accuracies.append(accuracy)
    loss = torch.stack(losses).mean()
    return loss, {"match": loss.detach(), "match_accuracy": torch.stack(accuracies).mean()}
