"""Windowed global alignment for long videos: memory bounded by the window, not the sequence length.

DUSt3R's aligner holds every edge of the graph in one optimisation, so a complete graph over a long video needs
memory quadratic in its length. Here the sequence is cut into windows of ``window`` frames that share ``overlap``
frames with the previous one; each window is aligned on its own (only the edges inside it are in memory at once),
and is chained onto the scene so far by the weighted similarity (Umeyama) that best maps the shared frames' points
of the new window onto their points already placed. Shared frames keep the earlier window's estimate.
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence, Union

import torch

from ..geometry import similarity_matrix, umeyama
from .align import Reconstruction, global_align
from .edges import EdgeStack, PairPrediction, check_pair_graph, stack_edges
from .graphs import frame_windows

__all__ = ["windowed_align"]


def windowed_align(edges: Union[Sequence[Union[PairPrediction, Mapping]], EdgeStack], *, window: int = 16,
                   overlap: int = 4, num_frames: Optional[int] = None, **align_options) -> Reconstruction:
    """Align a long sequence window by window and chain the windows into one scene.

    Args:
        edges: pairwise predictions as for :func:`~geoadapt.recon.global_align`; frames are in video order. Only
            edges with both frames inside one window are used: :func:`~geoadapt.recon.windowed_pair_graph` lists
            exactly those (O(N window) pairs), so the pair model need not run on any other.
        window: frames per window (the optimisation's memory is that of one window's edges).
        overlap: frames shared by consecutive windows (>= 1; a few frames make the chaining robust).
        num_frames: N, by default the largest frame index + 1.
        **align_options: passed to :func:`~geoadapt.recon.global_align` for every window (niter, lr, ...).

    Returns:
        a :class:`~geoadapt.recon.Reconstruction` in camera 0's frame; ``loss`` and ``init_loss`` are the means over
        windows, ``pairs`` / ``world_from_pair`` list the edges used (each from the last window holding it), and
        ``loss_history`` holds each window's final loss.

    Raises:
        ValueError: a window whose edges do not connect its frames (name and frame range given).
    """
    device = align_options.pop("device", None)
    stack = stack_edges(edges, num_frames, device=torch.device(device) if device is not None else None)
    n = stack.num_frames
    windows = frame_windows(n, window, overlap)
    height, width = stack.image_size
    zeros = stack.pts_i.new_zeros
    world_from_cam, depth, focal = zeros(n, 4, 4), zeros(n, height, width), zeros(n)
    points, conf = zeros(n, height, width, 3), zeros(n, height, width)
    pair_transform = {}
    losses, init_losses = [], []
    placed_until = 0
    for number, (start, stop) in enumerate(windows):
        inside = torch.nonzero((stack.i >= start) & (stack.i < stop) & (stack.j >= start) & (stack.j < stop)).flatten()
        local = stack.subset(inside, start, stop - start)
        check_pair_graph(local.num_frames, local.i.tolist(), local.j.tolist(),
                         context=f"window {number} (frames {start}..{stop - 1}): ")
        part = global_align(local, **align_options)
        if placed_until == 0:
            scale, rotation, translation = zeros(1) + 1, torch.eye(3, device=stack.pts_i.device)[None], zeros(1, 3)
        else:
            shared = slice(0, placed_until - start)
            weights = torch.minimum(part.conf[shared], conf[start:placed_until]).log().clamp_min(1e-6)
            scale, rotation, translation = umeyama(part.points[shared].reshape(1, -1, 3),
                                                   points[start:placed_until].reshape(1, -1, 3),
                                                   weights.reshape(1, -1))
        similarity = similarity_matrix(scale, rotation, translation)[0]
        fresh = slice(placed_until - start, stop - start)  # frames this window places first
        moved = similarity @ part.world_from_cam[fresh]
        moved[:, :3, :3] /= scale[0]  # poses stay rigid; the scale goes into depth
        world_from_cam[placed_until:stop] = moved
        depth[placed_until:stop] = scale[0] * part.depth[fresh]
        focal[placed_until:stop] = part.focal[fresh]
        points[placed_until:stop] = part.points[fresh] @ similarity[:3, :3].T + similarity[:3, 3]
        conf[placed_until:stop] = part.conf[fresh]
        for (i, j), transform in zip(part.pairs, similarity @ part.world_from_pair):
            pair_transform[(start + i, start + j)] = transform
        losses.append(part.loss)
        init_losses.append(part.init_loss)
        placed_until = stop
    pairs = sorted(pair_transform)
    world_from_pair = torch.stack([pair_transform[p] for p in pairs])
    pair_scale = world_from_pair[:, :3, :3].det().abs() ** (1 / 3)
    return Reconstruction(world_from_cam, focal, depth, points, conf, sum(losses) / len(losses),
                          sum(init_losses) / len(init_losses), pairs, world_from_pair, pair_scale, losses)
