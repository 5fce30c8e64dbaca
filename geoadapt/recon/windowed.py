"""Windowed global alignment for long videos: memory bounded by the window, not the sequence length.

DUSt3R's aligner holds every edge of the graph in one optimisation, so a complete graph over a long video needs
memory quadratic in its length. Here the sequence is cut into windows of ``window`` frames that share ``overlap``
frames with the previous one; each window's edges alone are stacked and aligned, and the window is chained onto the
scene so far by a similarity on the shared frames (:class:`~geoadapt.recon.chain.WindowChain`). The edges of the
whole sequence are never stacked together; for a video whose predictions should not even be held at once, see
:func:`geoadapt.infer.reconstruct_video` (predictions made window by window and released).
"""

from __future__ import annotations

from typing import List, Mapping, Optional, Sequence, Tuple, Union

import torch

from .align import Reconstruction, global_align
from .chain import ChainLink, WindowChain, WindowScene
from .edges import EdgeStack, PairEdge, _edge_field, _frame_index, check_pair_graph, stack_edges
from .graphs import frame_windows

__all__ = ["windowed_align"]

EdgesLike = Union[Sequence[Union[PairEdge, Mapping]], EdgeStack]


def _edge_frames(edges: EdgesLike) -> Tuple[List[int], List[int]]:
    """The ``(i, j)`` frame lists of ``edges`` (checked indices), without touching their tensors."""
    if isinstance(edges, EdgeStack):
        return edges.i.tolist(), edges.j.tolist()
    if isinstance(edges, (str, bytes, Mapping)) or not isinstance(edges, Sequence) or len(edges) == 0:
        raise TypeError(f"edges must be a non-empty list of PairEdge or dicts, or an EdgeStack, "
                        f"got {type(edges).__name__}")
    frames_i = [_frame_index(_edge_field(e, "i", k), f"edges[{k}].i") for k, e in enumerate(edges)]
    frames_j = [_frame_index(_edge_field(e, "j", k), f"edges[{k}].j") for k, e in enumerate(edges)]
    return frames_i, frames_j


def _window_edges(edges: EdgesLike, inside: List[int], start: int, count: int,
                  device: Optional[torch.device]) -> EdgeStack:
    """The edges at positions ``inside``, renumbered from ``start``, stacked (only these are in memory)."""
    if isinstance(edges, EdgeStack):
        local = edges.subset(torch.tensor(inside, dtype=torch.long, device=edges.i.device), start, count)
        return stack_edges(local, device=device)
    local = [{field: _edge_field(edges[k], field, k) for field in ("pts_i", "pts_j", "conf_i", "conf_j")}
             | {"i": _frame_index(_edge_field(edges[k], "i", k), "i") - start,
                "j": _frame_index(_edge_field(edges[k], "j", k), "j") - start} for k in inside]
    return stack_edges(local, count, device=device)


def windowed_align(edges: EdgesLike, *, window: int = 16, overlap: int = 4, num_frames: Optional[int] = None,
                   **align_options) -> Reconstruction:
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
        windows, ``pairs`` / ``world_from_pair`` list the edges used (each from the last window holding it),
        ``loss_history`` holds each window's final loss and ``links`` each window's :class:`ChainLink`.

    Raises:
        ValueError: a window whose edges do not connect its frames (name and frame range given).
    """
    device = align_options.pop("device", None)
    device = torch.device(device) if device is not None else None
    frames_i, frames_j = _edge_frames(edges)
    n = max(max(frames_i), max(frames_j)) + 1 if num_frames is None else num_frames
    if max(max(frames_i), max(frames_j)) >= n:
        raise ValueError(f"edges refer to frame {max(max(frames_i), max(frames_j))}, but num_frames is {n}")
    chain = WindowChain(fit_stride=1)
    scenes: List[WindowScene] = []
    links: List[ChainLink] = []
    pair_transform, losses, init_losses = {}, [], []
    for number, (start, stop) in enumerate(frame_windows(n, window, overlap)):
        inside = [k for k, (a, b) in enumerate(zip(frames_i, frames_j)) if start <= min(a, b) and max(a, b) < stop]
        check_pair_graph(stop - start, [frames_i[k] - start for k in inside], [frames_j[k] - start for k in inside],
                         context=f"window {number} (frames {start}..{stop - 1}): ")
        part = global_align(_window_edges(edges, inside, start, stop - start, device), **align_options)
        fresh, link, world_from_window = chain.add(start, part)
        scenes.append(fresh)
        links.append(link)
        for (i, j), transform in zip(part.pairs, world_from_window @ part.world_from_pair):
            pair_transform[(start + i, start + j)] = transform
        losses.append(part.loss)
        init_losses.append(part.init_loss)
    scene = WindowScene.concatenate(scenes)
    pairs = sorted(pair_transform)
    world_from_pair = torch.stack([pair_transform[p] for p in pairs])
    pair_scale = world_from_pair[:, :3, :3].det().abs() ** (1 / 3)
    return Reconstruction(scene.world_from_cam, scene.focal, scene.depth, scene.points, scene.conf,
                          sum(losses) / len(losses), sum(init_losses) / len(init_losses), pairs, world_from_pair,
                          pair_scale, losses, links)
