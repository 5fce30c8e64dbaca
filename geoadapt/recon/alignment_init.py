"""Minimum-spanning-tree initialisation of global alignment (DUSt3R's ``init="mst"``).

The strongest pair fixes the world frame; the tree's other pairs are chained onto it by weighted similarity
Procrustes (Umeyama) on the frame they share, giving every frame a point map in one world. Each frame's pose is
then the similarity from its own camera-frame point map (an edge where it is the first view) to its world points,
its focal the Weiszfeld estimate from that camera-frame point map, and its depth the z of its world points seen
from that pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

from ..geometry import estimate_focal, pnp_ransac, se3_from_rotation_translation, se3_inverse, umeyama
from .edges import EdgeStack

__all__ = ["InitialScene", "edge_scores", "frame_confidence", "init_minimum_spanning_tree"]


@dataclass
class InitialScene:
    """world_from_cam ``[N, 4, 4]`` (rigid), focal ``[N]``, depth ``[N, H, W]`` (> 0)."""

    world_from_cam: torch.Tensor
    focal: torch.Tensor
    depth: torch.Tensor


def edge_scores(stack: EdgeStack) -> torch.Tensor:
    """``[E]`` DUSt3R's edge score: mean confidence of view i times mean confidence of view j."""
    return stack.conf_i.flatten(1).mean(1) * stack.conf_j.flatten(1).mean(1)


def _similarity_apply(scale: torch.Tensor, rotation: torch.Tensor, translation: torch.Tensor,
                      points: torch.Tensor) -> torch.Tensor:
    """``s R p + t`` for one transform (``[1]``, ``[1, 3, 3]``, ``[1, 3]``) on points ``[..., 3]``."""
    return scale[0] * points @ rotation[0].T + translation[0]


def init_minimum_spanning_tree(stack: EdgeStack, weight_i: torch.Tensor, weight_j: torch.Tensor, *,
                               shared_focal: bool = False, min_conf: float = 3.0) -> InitialScene:
    """Initial poses, focals and depths from the maximum-score spanning tree of the pair graph.

    Args:
        stack: the checked edges.
        weight_i, weight_j: ``[E, H, W]`` alignment weights of the two point maps of every edge.
        shared_focal: one focal for all frames (the median of the per-frame estimates).
        min_conf: confidence above which pixels enter PnP, for a frame that is never the first view of an edge.

    Returns:
        an :class:`InitialScene` in the world frame of the strongest edge's first view.
    """
    n, (height, width) = stack.num_frames, stack.image_size
    device = stack.pts_i.device
    scores = edge_scores(stack).tolist()
    best = max(range(len(scores)), key=scores.__getitem__)
    frames_i, frames_j = stack.i.tolist(), stack.j.tolist()

    # Best directed edge per unordered pair; the tree maximises the total score.
    best_edge: dict = {}
    for e, (a, b) in enumerate(zip(frames_i, frames_j)):
        key = (min(a, b), max(a, b))
        if key not in best_edge or scores[e] > scores[best_edge[key]]:
            best_edge[key] = e
    keys = list(best_edge)
    rows, cols = [k[0] for k in keys], [k[1] for k in keys]
    # Negated scores: the minimum spanning tree of -score is the maximum-score tree (all scores are > 0).
    graph = coo_matrix(([-scores[best_edge[k]] for k in keys], (rows, cols)), shape=(n, n)).tocsr()
    tree = minimum_spanning_tree(graph)
    root = frames_i[best]
    order, predecessors = breadth_first_order(tree, root, directed=False, return_predecessors=True)

    world_points = [None] * n
    world_points[root] = stack.pts_i[best]
    for frame in order[1:].tolist():
        parent = int(predecessors[frame])
        e = best_edge[(min(frame, parent), max(frame, parent))]
        if frames_i[e] == parent:   # edge (parent, frame): parent's own points register it
            source, source_weight, target = stack.pts_i[e], weight_i[e], stack.pts_j[e]
        else:                       # edge (frame, parent): parent's points seen from frame register it
            source, source_weight, target = stack.pts_j[e], weight_j[e], stack.pts_i[e]
        transform = umeyama(source.reshape(1, -1, 3), world_points[parent].reshape(1, -1, 3),
                            source_weight.reshape(1, -1))
        world_points[frame] = _similarity_apply(*transform, target)
    world_points = torch.stack(world_points)  # [N, H, W, 3]

    # Per frame: its best edge as first view gives its camera-frame points (pose and focal).
    own_edge = [-1] * n
    for e in sorted(range(len(scores)), key=scores.__getitem__):  # ascending: the best edge is written last
        own_edge[frames_i[e]] = e
    has_own = torch.tensor([e >= 0 for e in own_edge], device=device)
    own = torch.tensor([max(e, 0) for e in own_edge], device=device)

    focal = estimate_focal(stack.pts_i[own], weights=weight_i[own])
    focal = torch.where(has_own, focal, focal[has_own].median())
    if shared_focal:
        focal = focal[has_own].median().expand(n).clone()

    _, rotation, translation = umeyama(stack.pts_i[own].reshape(n, -1, 3), world_points.reshape(n, -1, 3),
                                       weight_i[own].reshape(n, -1))
    world_from_cam = se3_from_rotation_translation(rotation, translation)
    conf = frame_confidence(stack)
    for frame in torch.nonzero(~has_own).flatten().tolist():
        # Never a first view (e.g. a one-directional oneref graph): PnP of its world points with its focal.
        mask = conf[frame] > min(min_conf, float(conf[frame].median()))
        cam_from_world = pnp_ransac(world_points[frame], float(focal[frame]), mask=mask)
        world_from_cam[frame] = se3_inverse(cam_from_world.to(world_from_cam))

    cam_points = (world_points.reshape(n, -1, 3) - world_from_cam[:, None, :3, 3]) @ world_from_cam[:, :3, :3]
    depth = cam_points[..., 2].reshape(n, height, width)
    # Points behind the camera or at zero depth cannot be represented in log-depth: clamp to a small positive depth.
    floor = 1e-3 * depth.abs().flatten(1).median(1).values.clamp_min(1e-12)
    depth = torch.maximum(depth, floor[:, None, None])
    return InitialScene(world_from_cam, focal, depth)


def frame_confidence(stack: EdgeStack) -> torch.Tensor:
    """``[N, H, W]`` each frame's confidence: the largest over the edges holding it (DUSt3R's ``im_conf``)."""
    n = stack.num_frames
    return torch.maximum(_frame_max(stack.conf_i, stack.i, n), _frame_max(stack.conf_j, stack.j, n))


def _frame_max(values: torch.Tensor, frames: torch.Tensor, num_frames: int) -> torch.Tensor:
    """``[N, H, W]`` the largest of ``values [E, H, W]`` over the edges of each frame (0 where none)."""
    out = values.new_zeros((num_frames,) + tuple(values.shape[1:]))
    index = frames.view(-1, 1, 1).expand_as(values)
    return out.scatter_reduce(0, index, values, reduce="amax", include_self=True)
