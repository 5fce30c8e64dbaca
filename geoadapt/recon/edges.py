"""Pairwise predictions (graph edges) in DUSt3R's form, checked and stacked for vectorised alignment."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional, Sequence, Union

import torch

from ..checks import ShapeError, check_shape

__all__ = ["PairEdge", "EdgeStack", "stack_edges", "check_pair_graph"]


@dataclass
class PairEdge:
    """One edge (i, j) of a pair graph: a pair model's pass on frames (i, j), as DUSt3R's ``pred1`` / ``pred2``.

    Attributes:
        i, j: frame indices (0-based, ``i != j``).
        pts_i: ``[H, W, 3]`` view i's points in i's camera frame (DUSt3R ``pred1["pts3d"]``).
        pts_j: ``[H, W, 3]`` view j's points in i's camera frame (DUSt3R ``pred2["pts3d_in_other_view"]``).
        conf_i, conf_j: ``[H, W]`` confidences (DUSt3R's ``1 + exp(x)``, so >= 1; alignment weights are their log).
    """

    i: int
    j: int
    pts_i: torch.Tensor
    pts_j: torch.Tensor
    conf_i: torch.Tensor
    conf_j: torch.Tensor


_FIELDS = ("i", "j", "pts_i", "pts_j", "conf_i", "conf_j")


@dataclass
class EdgeStack:
    """All edges of a pair graph stacked along a leading edge dimension E (what the aligner optimises on).

    Attributes:
        i, j: ``[E]`` long frame indices.
        pts_i, pts_j: ``[E, H, W, 3]``; conf_i, conf_j: ``[E, H, W]`` (as :class:`PairEdge`).
        num_frames: N; every frame 0..N-1 appears in some edge and the graph is connected.
    """

    i: torch.Tensor
    j: torch.Tensor
    pts_i: torch.Tensor
    pts_j: torch.Tensor
    conf_i: torch.Tensor
    conf_j: torch.Tensor
    num_frames: int

    @property
    def num_edges(self) -> int:
        return int(self.i.shape[0])

    @property
    def image_size(self) -> tuple:
        return tuple(self.pts_i.shape[1:3])

    def pairs(self) -> list:
        return list(zip(self.i.tolist(), self.j.tolist()))

    def subset(self, index: torch.Tensor, frame_offset: int, num_frames: int) -> "EdgeStack":
        """The edges ``index`` with frame numbers shifted down by ``frame_offset`` (a window of the graph)."""
        return EdgeStack(self.i[index] - frame_offset, self.j[index] - frame_offset, self.pts_i[index],
                         self.pts_j[index], self.conf_i[index], self.conf_j[index], num_frames)


def _edge_field(edge: object, field: str, position: int):
    if isinstance(edge, Mapping):
        if field not in edge:
            raise KeyError(f"edges[{position}] has no key {field!r}; every edge needs {', '.join(_FIELDS)} "
                           f"(got keys {sorted(edge)})")
        return edge[field]
    if not hasattr(edge, field):
        raise TypeError(f"edges[{position}] must be a dict or a PairEdge with {', '.join(_FIELDS)}, "
                        f"got {type(edge).__name__}")
    return getattr(edge, field)


def _frame_index(value: object, name: str) -> int:
    if isinstance(value, torch.Tensor) and value.numel() == 1 and not torch.is_floating_point(value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be a non-negative int frame index, got {value!r}")
    return value


def _connected_components(num_frames: int, i: Sequence[int], j: Sequence[int]) -> list:
    parent = list(range(num_frames))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in zip(i, j):
        parent[root(a)] = root(b)
    components: dict = {}
    for frame in range(num_frames):
        components.setdefault(root(frame), []).append(frame)
    return sorted(components.values())


def check_pair_graph(num_frames: int, frames_i: Sequence[int], frames_j: Sequence[int], context: str = "") -> None:
    """Raise ValueError unless every frame 0..N-1 is in some edge and the pair graph is connected."""
    covered = set(frames_i) | set(frames_j)
    missing = [frame for frame in range(num_frames) if frame not in covered]
    if missing:
        raise ValueError(f"{context}frames {missing[:10]}{' ...' if len(missing) > 10 else ''} appear in no edge: "
                         f"every frame 0..{num_frames - 1} needs at least one pairwise prediction")
    components = _connected_components(num_frames, frames_i, frames_j)
    if len(components) > 1:
        shown = "; ".join(f"{{{', '.join(map(str, c[:6]))}{', ...' if len(c) > 6 else ''}}}" for c in components[:4])
        raise ValueError(f"{context}the pair graph is disconnected ({len(components)} components: {shown}); global "
                         "alignment needs a connected graph: add pairs linking the components")


def stack_edges(edges: Union[Sequence[Union[PairEdge, Mapping]], EdgeStack],
                num_frames: Optional[int] = None, *, device: Optional[torch.device] = None) -> EdgeStack:
    """Check a list of pairwise predictions and stack it into an :class:`EdgeStack`.

    Args:
        edges: ``PairEdge`` objects or dicts with keys ``i, j, pts_i, pts_j, conf_i, conf_j``; an
            ``EdgeStack`` is returned unchanged (moved to ``device``).
        num_frames: N; by default the largest frame index + 1.
        device: where the stack lives (default: the first edge's device).

    Raises:
        ValueError / KeyError / TypeError / ShapeError: naming the edge and field at fault, for a missing field, a
        bad frame index, shapes that differ between edges, non-finite values, confidences <= 0, a frame that no
        edge covers, or a disconnected pair graph.
    """
    if isinstance(edges, EdgeStack):
        if device is None:
            return edges
        return EdgeStack(*(getattr(edges, f).to(device) for f in _FIELDS), edges.num_frames)
    if isinstance(edges, (str, bytes, Mapping)) or not isinstance(edges, Sequence):
        raise TypeError(f"edges must be a list of PairEdge or dicts, got {type(edges).__name__}")
    if len(edges) == 0:
        raise ValueError("edges is empty: global alignment needs at least one pairwise prediction")
    dims: dict = {}
    frames_i, frames_j, pts_i, pts_j, conf_i, conf_j = [], [], [], [], [], []
    for position, edge in enumerate(edges):
        a = _frame_index(_edge_field(edge, "i", position), f"edges[{position}].i")
        b = _frame_index(_edge_field(edge, "j", position), f"edges[{position}].j")
        if a == b:
            raise ValueError(f"edges[{position}] pairs frame {a} with itself; i and j must differ")
        tensors = {field: _edge_field(edge, field, position) for field in _FIELDS[2:]}
        for field, tensor in tensors.items():
            spec = "H W 3" if field.startswith("pts") else "H W"
            try:
                check_shape(tensor, f"edges[{position}].{field} (pair ({a}, {b}))", spec, dims)
            except ShapeError as error:
                raise ShapeError(f"{error}; every edge must have the same image size (H, W), and global alignment "
                                 "needs all frames at one resolution") from None
            if not torch.is_floating_point(tensor):
                raise TypeError(f"edges[{position}].{field} must be a floating-point tensor, got {tensor.dtype}")
            if not bool(torch.isfinite(tensor).all()):
                raise ValueError(f"edges[{position}].{field} (pair ({a}, {b})) holds NaN or infinite values")
        for field in ("conf_i", "conf_j"):
            if bool((tensors[field] <= 0).any()):
                raise ValueError(f"edges[{position}].{field} (pair ({a}, {b})) must be > 0 (DUSt3R confidences are "
                                 f">= 1), got a minimum of {float(tensors[field].min()):.3g}")
        frames_i.append(a)
        frames_j.append(b)
        pts_i.append(tensors["pts_i"])
        pts_j.append(tensors["pts_j"])
        conf_i.append(tensors["conf_i"])
        conf_j.append(tensors["conf_j"])

    largest = max(max(frames_i), max(frames_j))
    if num_frames is None:
        num_frames = largest + 1
    elif largest >= num_frames:
        raise ValueError(f"edges refer to frame {largest}, but num_frames is {num_frames}")
    check_pair_graph(num_frames, frames_i, frames_j)

    device = pts_i[0].device if device is None else device

    def stack(tensors: list) -> torch.Tensor:
        return torch.stack(tensors).to(device=device, dtype=torch.float32)

    index = torch.tensor
    return EdgeStack(index(frames_i, device=device), index(frames_j, device=device), stack(pts_i), stack(pts_j),
                     stack(conf_i), stack(conf_j), num_frames)
