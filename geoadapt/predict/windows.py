"""One window of a video reconstructed by the model, as a :class:`~geoadapt.recon.WindowScene` in its own frame.

Pair models (DUSt3R-style): every pair of ``graph`` inside the window is predicted in both orders, the point maps are
subsampled by ``stride`` and globally aligned (:func:`geoadapt.recon.global_align`); each frame's full-resolution
depth is its own best point map (the edge where it is view 0 with the highest mean confidence) brought to the
aligned scale by the median ratio of the two depths. Multi-view models (``backbone.multi_view``: VGGT, π³, or any
backbone that takes S views and returns points in view 0's frame) run once on the window's frames; their poses are
``world_from_cam`` where the backbone predicts it, else PnP of each view's points with the focal of view 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, List, Sequence, Tuple

import torch

from ..checks import check_in_range, check_shape
from ..geometry import (depth_to_points, estimate_focal, intrinsics_from_focal, pnp_ransac, se3_inverse,
                        transform_points)
from ..recon import PairEdge, WindowScene, global_align, make_pair_graph

__all__ = ["WindowSettings", "predict_window", "both_order_views"]

FOCAL_RANGE = {"min_focal": 0.5, "max_focal": 3.5}
"""Focals estimated from a multi-view model's points are kept within 0.5 to 3.5 times that of a 60 degree field of
view (DUSt3R's PnP range), so a degenerate point map cannot give a zero or infinite focal."""


@dataclass
class WindowSettings:
    """How a pair model's window is aligned.

    Attributes:
        graph: the pair graph inside a window (:func:`~geoadapt.recon.make_pair_graph` names; ``swin-2``: each frame
            with its next two).
        niter: Adam steps of each window's global alignment.
        stride: the alignment runs on point maps subsampled by this stride (its cost falls with stride^2).
        batch_size: pairs per forward pass.
        shared_focal: one focal for the window's frames (one camera, as an endoscope's).
    """

    graph: str = "swin-2"
    niter: int = 100
    stride: int = 4
    batch_size: int = 4
    shared_focal: bool = True

    def __post_init__(self) -> None:
        make_pair_graph(2, self.graph)  # a bad graph name fails here, before any frame is read
        check_in_range(self.niter, "niter", low=0)
        check_in_range(self.stride, "stride", low=1)
        check_in_range(self.batch_size, "batch_size", low=1)


@torch.no_grad()
def predict_window(model: torch.nn.Module, images: torch.Tensor, settings: WindowSettings) -> WindowScene:
    """The scene of one window: ``images [S, 3, h, w]`` in [0, 1] on the model's device -> :class:`WindowScene`
    (``[S, h, w]`` maps at the model input resolution)."""
    check_shape(images, "images", "S 3 H W")
    if getattr(model, "multi_view", False):
        return _multi_view_window(model, images)
    return _pair_window(model, images, settings)


def both_order_views(model: torch.nn.Module, images: torch.Tensor, pairs: Sequence[Tuple[int, int]],
                     batch_size: int) -> Iterator[Tuple[int, int, torch.Tensor, torch.Tensor]]:
    """``(view 0, view 1, points [2, h, w, 3] in view 0's frame, conf [2, h, w])`` of every pair (i, j) of ``pairs``
    in both orders, (i, j) then (j, i), ``batch_size`` pairs per :meth:`forward_both_orders` call."""
    for first in range(0, len(pairs), batch_size):
        batch = pairs[first:first + batch_size]
        forward, reverse = model.forward_both_orders(torch.stack([images[[i, j]] for i, j in batch]))
        for k, (i, j) in enumerate(batch):
            yield i, j, forward.points[k].float(), forward.conf[k].float()
            yield j, i, reverse.points[k].float(), reverse.conf[k].float()


def _pair_edges(model: torch.nn.Module, images: torch.Tensor, settings: WindowSettings
                ) -> Tuple[List[PairEdge], torch.Tensor, torch.Tensor]:
    """Both orders of every pair of the window graph: the subsampled edges, and each frame's best own point map
    ``[S, h, w, 3]`` with its confidence ``[S, h, w]`` at full resolution."""
    count, stride = images.shape[0], settings.stride
    pairs = make_pair_graph(count, settings.graph, symmetrize=False)
    edges: List[PairEdge] = []
    own_points = images.new_zeros(count, *images.shape[-2:], 3)
    own_conf = images.new_zeros(count, *images.shape[-2:])
    own_score = [-1.0] * count
    for view0, view1, points, conf in both_order_views(model, images, pairs, settings.batch_size):
        low_points, low_conf = points[:, ::stride, ::stride], conf[:, ::stride, ::stride]
        edges.append(PairEdge(view0, view1, low_points[0], low_points[1], low_conf[0], low_conf[1]))
        score = float(conf[0].mean())
        if score > own_score[view0]:
            own_score[view0], own_points[view0], own_conf[view0] = score, points[0], conf[0]
    return edges, own_points, own_conf


def _pair_window(model: torch.nn.Module, images: torch.Tensor, settings: WindowSettings) -> WindowScene:
    count, (height, width), stride = images.shape[0], images.shape[-2:], settings.stride
    edges, own_points, own_conf = _pair_edges(model, images, settings)
    aligned = global_align(edges, num_frames=count, niter=settings.niter, shared_focal=settings.shared_focal)
    own_depth = own_points[..., 2]
    low = own_depth[:, ::stride, ::stride]
    ratio = torch.where(low > 0, aligned.depth / low.clamp_min(1e-12), torch.nan)
    scale = ratio.flatten(1).nanmedian(dim=1).values.nan_to_num(1.0)
    depth = scale[:, None, None] * own_depth
    focal = aligned.focal * stride
    points = transform_points(aligned.world_from_cam, depth_to_points(depth, intrinsics_from_focal(focal, height, width)))
    return WindowScene(aligned.world_from_cam, depth, focal, points, own_conf, float(scale.median()))


def _multi_view_window(model: torch.nn.Module, images: torch.Tensor) -> WindowScene:
    output = model(images[None])
    points, conf = output.points[0].float(), output.conf[0].float()
    height, width = points.shape[1:3]
    if output.world_from_cam is not None:
        world_from_cam = output.world_from_cam[0].float()
    else:
        world_from_cam = _poses_by_pnp(points, conf)
    cam_points = transform_points(se3_inverse(world_from_cam), points)
    depth = output.depth[0].float() if output.depth is not None else cam_points[..., 2]
    if output.intrinsics is not None:
        focal = output.intrinsics[0, :, :2, :2].diagonal(dim1=-2, dim2=-1).mean(-1).float()
    else:
        focal = estimate_focal(cam_points, **FOCAL_RANGE)
    points = transform_points(world_from_cam, depth_to_points(depth, intrinsics_from_focal(focal, height, width)))
    return WindowScene(world_from_cam, depth, focal, points, conf)


def _poses_by_pnp(points: torch.Tensor, conf: torch.Tensor) -> torch.Tensor:
    """``[S, 4, 4]`` world_from_cam of views whose points ``[S, h, w, 3]`` are in view 0's frame: view 0 is the
    identity, the others PnP with view 0's focal (one camera) on their more confident half."""
    focal = float(estimate_focal(points[:1], **FOCAL_RANGE)[0])
    poses = [torch.eye(4, dtype=torch.float64)]
    for view in range(1, points.shape[0]):
        confident = conf[view] >= conf[view].median()
        poses.append(se3_inverse(pnp_ransac(points[view].cpu(), focal, mask=confident.cpu())[None])[0])
    return torch.stack(poses).to(points)
