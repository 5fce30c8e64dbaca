"""Relative rotation from the decoders' cross-attention matches and each view's own-frame points, against the dense
Procrustes of the pose protocol.

The matching term of pretraining (``objective.match_weight``) teaches the first head of every decoder block's
cross-attention where each token's surface lies in the other view. This check asks whether those token matches,
with the points each view predicts in its own frame (X^(s;s) of the pass (s, t), X^(t;t) of the pass (t, s)), give
a better pair pose than the default ``procrustes`` (every pixel of X^(t;s) against X^(t;t)). Per pair: the match of
every token of both views (the attention's best key, or the attention-weighted mean position over the 3 x 3 keys
around it), the own-frame points at the matched pixels, then a similarity Procrustes weighted by the attention's
peak, refitted three times without the matches whose residual exceeds 2.5 times the median::

    python benchmarks/attention_pose.py --scenes runs/pretrain_data/mixed_lit_heldout_views6 [--pretrained FILE]

Reported as the pose protocol's RPE rotation (per sequence the RMS of the per-pair error, averaged over sequences),
beside a model that predicts no motion.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path
from typing import Dict, List, Tuple

import torch
import torch.nn.functional as F

import geoadapt
from geoadapt.eval.evaluate import open_eval_dataset
from geoadapt.geometry import relative_pose_from_points, rotation_angle, se3_inverse
from geoadapt.output import GeometryOutput
from geoadapt.plugins.losses.matching import capture_cross_attention
from geoadapt.predict import relative_pose_from_pair

from docs_block import add_write_docs_argument, written_to_docs

OUTLIER_FACTOR = 2.5
REFITS = 3


def points_at(points: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """Bilinear samples ``[N, 3]`` of ``points [H, W, 3]`` at ``pixels [N, 2]`` (u, v; pixel centres at integers)."""
    height, width, _ = points.shape
    grid = torch.stack([(pixels[:, 0] + 0.5) / width * 2 - 1, (pixels[:, 1] + 0.5) / height * 2 - 1], -1)
    sampled = F.grid_sample(points.permute(2, 0, 1)[None], grid[None, None].to(points.dtype), align_corners=False)
    return sampled[0, :, 0].T


def token_matches(logits: torch.Tensor, grid: Tuple[int, int], patch: int,
                  refine: bool) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(query_pixels [N, 2], key_pixels [N, 2], peak [N])`` from one head's scores ``logits [N, M]``: each
    query token's centre, its best key's centre (``refine``: the attention-weighted mean over the 3 x 3 keys around
    it), and the attention's peak probability."""
    rows, cols = grid
    prob = logits.double().softmax(-1)
    best = prob.argmax(-1)
    best_row, best_col = (best // cols).double(), (best % cols).double()
    if refine:
        key_rows = torch.arange(rows, dtype=torch.float64).view(1, rows, 1)
        key_cols = torch.arange(cols, dtype=torch.float64).view(1, 1, cols)
        near = ((key_rows - best_row.view(-1, 1, 1)).abs() <= 1) & ((key_cols - best_col.view(-1, 1, 1)).abs() <= 1)
        weights = torch.where(near, prob.view(-1, rows, cols), torch.zeros(()).double())
        weights = weights / weights.sum((1, 2), keepdim=True)
        best_row, best_col = (weights * key_rows).sum((1, 2)), (weights * key_cols).sum((1, 2))
    query = torch.arange(rows * cols)
    centre = lambda row, col: torch.stack([(col + 0.5) * patch - 0.5, (row + 0.5) * patch - 0.5], -1)  # noqa: E731
    return centre((query // cols).double(), (query % cols).double()), centre(best_row, best_col), prob.max(-1).values


def robust_similarity(source: torch.Tensor, target: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``target_from_source [4, 4]`` (a similarity) fitted to ``[N, 3]`` pairs, dropping large residuals."""
    for refit in range(REFITS + 1):
        transform = relative_pose_from_points(source[None, None], target[None, None], weights[None, None],
                                              with_scale=True)[0]
        if refit == REFITS:
            return transform
        residual = (source @ transform[:3, :3].T + transform[:3, 3] - target).norm(dim=-1)
        weights = weights * (residual <= OUTLIER_FACTOR * residual[weights > 0].median()).double()


@torch.no_grad()
def pair_rotation_errors(model: torch.nn.Module, sample: Dict) -> Dict[str, float]:
    """Rotation error (degrees) of each method on one pair, and the true rotation angle (``no motion``)."""
    images = sample["images"][None]
    with capture_cross_attention([model.dec_blocks, model.dec_blocks2]) as records:
        output = model(torch.cat([images, images.flip(1)]))
    world_from_cam = sample["world_from_cam"].double()
    true_rotation = (se3_inverse(world_from_cam[1]) @ world_from_cam[0])[:3, :3]

    def error(rotation: torch.Tensor) -> float:
        return float(torch.rad2deg(rotation_angle(rotation.T @ true_rotation)))

    forward = GeometryOutput(points=output.points[:1], conf=output.conf[:1])
    reverse = GeometryOutput(points=output.points[1:], conf=output.conf[1:])
    errors = {"no motion": float(torch.rad2deg(rotation_angle(true_rotation))),
              "procrustes": error(relative_pose_from_pair(forward, reverse)[0][0, :3, :3].double())}
    own_s, own_t = output.points[0, 0].double(), output.points[1, 0].double()
    grid = (own_s.shape[0] // model.patch_size, own_s.shape[1] // model.patch_size)
    for blocks in ("last block", "all blocks"):
        for refine in (False, True):
            source: List[torch.Tensor] = []
            target: List[torch.Tensor] = []
            peaks: List[torch.Tensor] = []
            # In the pass (s, t) the first decoder's tokens are view s's looking at view t, the second's the reverse.
            for store, (query_points, key_points, query_is_s) in zip(records, ((own_s, own_t, True),
                                                                                (own_t, own_s, False))):
                chosen = store[-1:] if blocks == "last block" else store
                logits = torch.stack([module.attention_logits(*args)[0, 0] for module, args in chosen]).mean(0)
                query_pixels, key_pixels, peak = token_matches(logits, grid, model.patch_size, refine)
                at_query, at_key = points_at(query_points, query_pixels), points_at(key_points, key_pixels)
                source.append(at_query if query_is_s else at_key)
                target.append(at_key if query_is_s else at_query)
                peaks.append(peak)
            similarity = robust_similarity(torch.cat(source), torch.cat(target), torch.cat(peaks))
            rotation = similarity[:3, :3] / similarity[:3, :3].det().abs() ** (1 / 3)
            errors[f"attention matches, {blocks}, {'3 x 3 mean' if refine else 'best key'}"] = error(rotation)
    return errors


def rpe_rotation(errors: Dict[str, List[float]]) -> float:
    """Per sequence the RMS of the pair errors, averaged over sequences (the pose protocol's RPE rotation)."""
    return sum(math.sqrt(sum(e * e for e in values) / len(values)) for values in errors.values()) / len(errors)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=Path, required=True, help="held-out synthetic_scenes folder, 3+ views")
    parser.add_argument("--pretrained", default="bundled", help="dust3r_mini weights (default: the bundled ones)")
    add_write_docs_argument(parser, "attention_pose")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(1)
        model = geoadapt.create_backbone("dust3r_mini", pretrained=args.pretrained).eval()
        dataset = open_eval_dataset("synthetic_scenes", str(args.scenes))
        errors: Dict[str, Dict[str, List[float]]] = defaultdict(lambda: defaultdict(list))
        for index in range(len(dataset)):
            sample = dataset[index]
            for method, value in pair_rotation_errors(model, sample).items():
                errors[method][sample["sequence"]].append(value)
        print(f"| pair pose ({len(dataset)} pairs of {args.scenes.name}) | RPE rotation (deg) |\n|---|---|")
        for method, per_sequence in errors.items():
            print(f"| {method} | {rpe_rotation(per_sequence):.2f} |")


if __name__ == "__main__":
    main()
