"""Trajectories from consecutive pair poses: scales linked through each shared frame's median depth, then chained.

Each pair (k, k+1) gives ``cam_{k+1}_from_cam_k`` in its own scale (:func:`geoadapt.predict.relative_pose_from_pair`);
frame k+1 is seen by pair k (its view 1) and by pair k+1 (its view 0), and the ratio of those two median depths
links the two scales. ``geoadapt eval`` (the pose protocol and its clips) and ``geoadapt infer --align none`` chain
their pairs here.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple

import torch

from ..geometry import se3_inverse
from .pairs import PairPrediction, predict_pairs

__all__ = ["MAX_LINK_RATIO", "pair_scales", "chain_pair_poses", "pair_record", "chain_records", "chain_trajectory"]

MAX_LINK_RATIO = 1e3
"""Scale links between consecutive pairs are clipped to [1 / MAX_LINK_RATIO, MAX_LINK_RATIO]."""


def pair_scales(links: Sequence[Tuple[float, float]]) -> List[float]:
    """The scale of each pair k relative to pair 0, from ``links[k-1] = (median z of frame k as pair k-1 sees it,
    median z of frame k as pair k sees it)``: ``N-2`` links give ``N-1`` factors (the first is 1)."""
    factors = [1.0]
    for previous, current in links:
        # A degenerate pair (a median depth <= 0 from an untrained model) must not blow the trajectory up.
        ratio = float(previous) / float(current) if float(previous) > 0 and float(current) > 0 else 1.0
        factors.append(factors[-1] * min(max(ratio, MAX_LINK_RATIO ** -1), MAX_LINK_RATIO))
    return factors


def chain_pair_poses(pair_poses: Sequence[torch.Tensor], links: Sequence[Tuple[float, float]]) -> torch.Tensor:
    """Chain the relative poses of consecutive pairs (k, k+1) into one trajectory with a consistent scale.

    Each pair's translation is in its own forward pass's scale. Frame k+1 is seen by pair k (its view 1, in
    frame k+1: :func:`geoadapt.predict.view1_depth`) and by pair k+1 (its view 0), so the ratio of the two median
    depths links the scales of consecutive pairs (:func:`pair_scales`).

    Args:
        pair_poses: N-1 tensors ``[4, 4]``, ``cam_{k+1}_from_cam_k`` of pair k in pair k's scale.
        links: N-2 tuples ``(median z of frame k+1 from pair k, median z of frame k+1 from pair k+1)``.

    Returns:
        ``world_from_cam [N, 4, 4]`` with world = frame 0, in the scale of pair 0.
    """
    if len(links) != max(len(pair_poses) - 1, 0):
        raise ValueError(f"need {max(len(pair_poses) - 1, 0)} depth links for {len(pair_poses)} pair poses, "
                         f"got {len(links)}")
    dtype = pair_poses[0].dtype if pair_poses else torch.float32
    trajectory: List[torch.Tensor] = [torch.eye(4, dtype=dtype)]
    for cam_next_from_cam, scale in zip(pair_poses, pair_scales(links)):
        step = cam_next_from_cam.detach().cpu().to(dtype).clone()
        step[:3, 3] = step[:3, 3] * scale
        trajectory.append(trajectory[-1] @ se3_inverse(step))
    return torch.stack(trajectory)


def pair_record(prediction: PairPrediction, index: int, frames: Tuple[int, int],
                gt: Optional[torch.Tensor] = None) -> Dict[str, Any]:
    """What chaining keeps of one pair: its pose, the two median depths that link scales, and its GT poses."""
    return {"frame": frames[0], "next": frames[1], "pose": prediction.cam1_from_cam0[index].double().cpu(),
            "own_median": float(prediction.depth[index].median()),
            "next_median": float(prediction.next_depth[index].median()),
            "gt": None if gt is None else gt.double().cpu()}


def chain_records(run: Sequence[Dict[str, Any]]) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
    """``(pred world_from_cam [K+1, 4, 4], gt world_from_cam [K+1, 4, 4] or None)`` of a run of K pair records."""
    links = [(previous["next_median"], current["own_median"]) for previous, current in zip(run[:-1], run[1:])]
    pred = chain_pair_poses([record["pose"] for record in run], links)
    if run[0].get("gt") is None:
        return pred, None
    gt = torch.stack([record["gt"][0] for record in run] + [run[-1]["gt"][1]])
    return pred, gt


def chain_trajectory(model, images: torch.Tensor, batch_size: int, pose_method: str) -> torch.Tensor:
    """``world_from_cam [N, 4, 4]`` of frames ``images [N, 3, H, W]`` from the model's consecutive pair poses,
    chained with linked pair scales (world = frame 0)."""
    records = []
    for start in range(0, len(images) - 1, batch_size):
        stop = min(start + batch_size, len(images) - 1)
        pairs = torch.stack([images[start:stop], images[start + 1:stop + 1]], dim=1)
        prediction = predict_pairs(model, pairs, poses=True, pose_method=pose_method)
        records += [pair_record(prediction, k, (start + k, start + k + 1)) for k in range(stop - start)]
    return chain_records(records)[0]
