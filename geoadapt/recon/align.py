"""Global alignment of pairwise point maps into one scene (DUSt3R's ``PointCloudOptimizer``, vectorised).

Unknowns: per frame a log-depth map, a pose ``world_from_cam`` (unit quaternion + translation) and a focal
(shared or per frame, principal point at the image centre); per edge a similarity ``world_from_pair`` (quaternion,
translation, log-scale) placing the pair's point maps (in view i's frame) in the world. The loss is DUSt3R's:

    sum_e sum_p  w_i |X_i(p) - S_e pts_i(p)| + w_j |X_j(p) - S_e pts_j(p)|,     w = log(conf)

with ``X_k(p) = world_from_cam_k (depth_k(p) K_k^-1 [u, v, 1])``, normalised by ``E H W``; the geometric mean of
the pair scales is held at ``base_scale`` so the scene cannot shrink to a point. All edges are evaluated in one
batched pass (no Python loop over edges inside an optimisation step), so memory grows with the number of edges
(``E H W``), not with N^2 unless the graph is complete.

Conventions: :mod:`geoadapt.conventions` (OpenCV axes, ``a_from_b``, depth = z, principal point (W/2, H/2)).
The returned world frame is camera 0's (``world_from_cam[0]`` is the identity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Mapping, Optional, Sequence, Tuple, Union

import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion
from torch import nn

from ..checks import check_choice, check_in_range
from ..geometry import (depth_to_points, intrinsics_from_focal, pixel_grid, se3_from_rotation_translation,
                        se3_inverse, similarity_matrix, transform_points, umeyama)
from .edges import EdgeStack, PairEdge, stack_edges
from .alignment_init import frame_confidence, init_minimum_spanning_tree

__all__ = ["Reconstruction", "GlobalAligner", "global_align", "SCHEDULES", "INITS"]

SCHEDULES = ("cosine", "linear")
INITS = ("mst", "identity")
FOCAL_BREAK = 20.0
"""The focal is optimised as FOCAL_BREAK * log(focal) (as DUSt3R): a step of lr changes it by lr / 20 in log."""


@dataclass
class Reconstruction:
    """One scene from many pairwise predictions.

    Attributes:
        world_from_cam: ``[N, 4, 4]`` rigid camera-to-world poses; the world is camera 0's frame.
        focal: ``[N]`` focal lengths in pixels (principal point at (W/2, H/2)).
        depth: ``[N, H, W]`` z-depth maps.
        points: ``[N, H, W, 3]`` world points of every pixel.
        conf: ``[N, H, W]`` per-frame confidence (the largest over the edges containing the frame, as DUSt3R).
        loss: the alignment loss at the returned solution.
        init_loss: the loss right after initialisation (before the gradient steps).
        pairs: the ``(i, j)`` of every edge, in input order.
        world_from_pair: ``[E, 4, 4]`` similarity (scale included) from each edge's frame (its view i) to the world.
        pair_scale: ``[E]`` the scale of each ``world_from_pair``.
        loss_history: the loss at every optimisation step.
        links: for a windowed alignment, how each window was chained (:class:`~geoadapt.recon.chain.ChainLink`).
    """

    world_from_cam: torch.Tensor
    focal: torch.Tensor
    depth: torch.Tensor
    points: torch.Tensor
    conf: torch.Tensor
    loss: float
    init_loss: float
    pairs: List[Tuple[int, int]]
    world_from_pair: torch.Tensor
    pair_scale: torch.Tensor
    loss_history: List[float] = field(default_factory=list)
    links: list = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return int(self.world_from_cam.shape[0])

    @property
    def intrinsics(self) -> torch.Tensor:
        """``[N, 3, 3]`` pinhole K (fx = fy = focal, principal point at the image centre)."""
        height, width = self.depth.shape[-2:]
        return intrinsics_from_focal(self.focal, height, width)


def _quaternion(rotation: torch.Tensor) -> torch.Tensor:
    return rotation_matrix_to_quaternion(rotation.contiguous())


def _rotation(quaternion: torch.Tensor) -> torch.Tensor:
    return quaternion_to_rotation_matrix(nn.functional.normalize(quaternion, dim=-1))


class _PairResidualLoss(torch.autograd.Function):
    """``sum_s w_s . dist(world[frame_s] - S_edge(s) [p_s; 1])`` over the 2E sides, with a hand-written backward.

    Autograd would take about twice as many passes over the ``[2E, 3, HW]`` residual (the bulk of every step); here
    forward is gather + one batched product + the squared norm, backward one scale, one scatter-add and one batched
    product. Sides ``s < E`` are the edges' view i, ``s >= E`` their view j (edge ``s mod E``).

    Shapes: world ``[N, 3, HW]``, similarity ``[E, 3, 4]``, points ``[2E, 4, HW]``, weight ``[2E, HW]``,
    side_frame ``[2E]``.
    """

    @staticmethod
    def forward(ctx, world, similarity, points, weight, side_frame, l1: bool):
        residual = torch.baddbmm(world[side_frame], similarity.repeat(2, 1, 1), points, alpha=-1)
        squared = residual[:, 0] * residual[:, 0]
        squared.addcmul_(residual[:, 1], residual[:, 1]).addcmul_(residual[:, 2], residual[:, 2])
        if l1:
            distance = squared.clamp_min_(1e-24).sqrt_()
            loss = torch.dot(distance.flatten(), weight.flatten())
            coefficient = weight / distance   # d|r|/dr = r / |r|
        else:
            loss = torch.dot(squared.flatten(), weight.flatten())
            coefficient = 2 * weight
        ctx.save_for_backward(residual, coefficient, points, side_frame)
        ctx.num_frames = world.shape[0]
        return loss

    @staticmethod
    def backward(ctx, grad_loss):
        residual, coefficient, points, side_frame = ctx.saved_tensors
        grad_residual = residual * (coefficient * grad_loss).unsqueeze(1)
        grad_world = grad_residual.new_zeros((ctx.num_frames,) + tuple(grad_residual.shape[1:]))
        grad_world.index_add_(0, side_frame, grad_residual)
        grad_sides = torch.bmm(grad_residual, points.transpose(1, 2)).neg_()  # [2E, 3, 4]
        num_edges = grad_sides.shape[0] // 2
        grad_similarity = grad_sides[:num_edges] + grad_sides[num_edges:]
        return grad_world, grad_similarity, None, None, None, None


class GlobalAligner(nn.Module):
    """The parameters and loss of global alignment (the module twin of :func:`global_align`).

    Args:
        edges: a checked :class:`EdgeStack` (see :func:`~geoadapt.recon.stack_edges`).
        shared_focal: one focal for all frames.
        base_scale: the geometric mean of the pair scales (fixes the global scale, as DUSt3R's 0.5).
        conf_transform: ``"log"`` (DUSt3R: weight = log(conf), clamped at 0) or ``"none"`` (weight = conf).
        dist: ``"l1"`` (Euclidean distance, DUSt3R's default) or ``"l2"`` (squared distance).

    ``forward()`` returns the scalar loss; :meth:`reconstruction` the current scene.
    """

    def __init__(self, edges: EdgeStack, *, shared_focal: bool = False, base_scale: float = 0.5,
                 conf_transform: str = "log", dist: str = "l1"):
        super().__init__()
        check_choice(conf_transform, "conf_transform", ("log", "none"))
        check_choice(dist, "dist", ("l1", "l2"))
        check_in_range(base_scale, "base_scale", low=0, low_inclusive=False)
        self.edges = edges
        self.dist = dist
        self.base_scale = base_scale
        n, e = edges.num_frames, edges.num_edges
        height, width = edges.image_size
        device = edges.pts_i.device

        def weight(conf: torch.Tensor) -> torch.Tensor:
            return conf.log().clamp_min(0) if conf_transform == "log" else conf

        # Both point maps of every edge as one batch of 2E "sides": side s belongs to frame side_frame[s] and
        # edge s mod E.
        # Coordinate-major [2E, 4, HW] (x, y, z, 1) points: on CPU, batched 3x3 products and reductions over a last
        # dimension of 3 are several times slower than over HW; the row of ones carries the pair translation.
        points = torch.cat((edges.pts_i, edges.pts_j)).reshape(2 * e, -1, 3).transpose(1, 2)
        self.register_buffer("side_points", torch.cat((points, torch.ones_like(points[:, :1])), 1).contiguous(),
                             persistent=False)
        self.register_buffer("side_weight", weight(torch.cat((edges.conf_i, edges.conf_j))).reshape(2 * e, -1),
                             persistent=False)
        self.register_buffer("side_frame", torch.cat((edges.i, edges.j)), persistent=False)
        pp = torch.tensor([width / 2, height / 2], device=device)
        self.register_buffer("centred_pixels", (pixel_grid(height, width, device=device) - pp).reshape(-1, 2).T
                             .contiguous(), persistent=False)  # [2, HW]
        self.normaliser = float(e * height * width)

        # Frames then edges share one quaternion / translation tensor: one rotation conversion per step.
        self.quaternion = nn.Parameter(torch.tensor([1.0, 0, 0, 0], device=device).repeat(n + e, 1))
        self.translation = nn.Parameter(torch.zeros(n + e, 3, device=device))
        self.log_depth = nn.Parameter(torch.zeros(n, height * width, device=device))
        self.pair_log_scale = nn.Parameter(torch.zeros(e, device=device))
        self.focal_param = nn.Parameter(torch.full((1 if shared_focal else n,), FOCAL_BREAK * math.log(max(height, width)),
                                                   device=device))

    @property
    def num_frames(self) -> int:
        return self.edges.num_frames

    @property
    def weight_i(self) -> torch.Tensor:
        """``[E, H, W]`` alignment weights of the edges' view i (weight_j: view j)."""
        return self.side_weight[: self.edges.num_edges].view(-1, *self.edges.image_size)

    @property
    def weight_j(self) -> torch.Tensor:
        return self.side_weight[self.edges.num_edges:].view(-1, *self.edges.image_size)

    def focal(self) -> torch.Tensor:
        """``[N]`` focal lengths."""
        return (self.focal_param / FOCAL_BREAK).exp().expand(self.num_frames)

    def pair_scale(self) -> torch.Tensor:
        """``[E]`` pair scales, geometric mean held at ``base_scale``."""
        log_scale = self.pair_log_scale
        return (log_scale - log_scale.mean() + math.log(self.base_scale)).exp()

    def _world_points(self, rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
        """``[N, 3, HW]`` world points of every pixel (coordinate-major). Written out rather than via depth_to_points
        and transform_points because this runs at every step and the layout matters for speed."""
        depth = self.log_depth.exp().unsqueeze(1)  # [N, 1, HW]
        rays = torch.cat((self.centred_pixels / self.focal()[:, None, None], torch.ones_like(depth)), dim=1)
        return torch.baddbmm(translation.unsqueeze(-1), rotation, depth * rays)

    def forward(self) -> torch.Tensor:
        n = self.num_frames
        rotation = _rotation(self.quaternion)
        world = self._world_points(rotation[:n], self.translation[:n])
        scale = self.pair_scale()[:, None, None]
        pair_similarity = scale * torch.cat((rotation[n:], self.translation[n:, :, None]), dim=2)  # [E, 3, 4]
        loss = _PairResidualLoss.apply(world, pair_similarity, self.side_points, self.side_weight, self.side_frame,
                                       self.dist == "l1")
        return loss / self.normaliser

    @torch.no_grad()
    def set_scene(self, world_from_cam: torch.Tensor, depth: torch.Tensor, focal: torch.Tensor) -> None:
        """Set the frames' poses ``[N, 4, 4]``, depths ``[N, H, W]`` and focals ``[N]``, then every pair's
        similarity by weighted Umeyama of its two point maps onto those frames' world points, and normalise the
        global scale so that the pair scales' geometric mean is ``base_scale``."""
        n = self.num_frames
        self.quaternion[:n] = _quaternion(world_from_cam[:, :3, :3])
        self.translation[:n] = world_from_cam[:, :3, 3]
        self.log_depth.copy_(depth.reshape(n, -1).log())
        self.focal_param.copy_((FOCAL_BREAK * focal.log())[: self.focal_param.shape[0]])
        world = self._world_points(world_from_cam[:, :3, :3], world_from_cam[:, :3, 3]).transpose(1, 2)
        e = self.edges.num_edges
        source = self.side_points[:, :3].transpose(1, 2).reshape(2, e, -1, 3).transpose(0, 1).reshape(e, -1, 3)
        target = world[self.side_frame].reshape(2, e, -1, 3).transpose(0, 1).reshape(e, -1, 3)
        weights = self.side_weight.reshape(2, e, -1).transpose(0, 1).reshape(e, -1)
        scale, rotation, translation = umeyama(source, target, weights.clamp_min(1e-6))
        rescale = self.base_scale / scale.log().mean().exp()
        self.quaternion[n:] = _quaternion(rotation)
        self.translation[n:] = translation / scale[:, None]  # forward multiplies by the scale
        self.pair_log_scale.copy_((scale * rescale).log())
        self.translation[:n] *= rescale
        self.log_depth += math.log(rescale)

    @torch.no_grad()
    def reconstruction(self, loss: float, init_loss: float, loss_history: Sequence[float] = ()) -> Reconstruction:
        """The current scene, re-expressed in camera 0's frame."""
        n = self.num_frames
        rotation = _rotation(self.quaternion)
        world_from_cam = se3_from_rotation_translation(rotation[:n], self.translation[:n])
        scale = self.pair_scale()
        world_from_pair = similarity_matrix(scale, rotation[n:], scale[:, None] * self.translation[n:])
        cam0_from_world = se3_inverse(world_from_cam[:1])
        world_from_cam = cam0_from_world @ world_from_cam
        world_from_pair = cam0_from_world @ world_from_pair
        height, width = self.edges.image_size
        depth = self.log_depth.exp().reshape(n, height, width)
        focal = self.focal().clone()
        points = transform_points(world_from_cam, depth_to_points(depth, intrinsics_from_focal(focal, height, width)))
        conf = frame_confidence(self.edges)
        return Reconstruction(world_from_cam, focal, depth, points, conf, float(loss), float(init_loss),
                              self.edges.pairs(), world_from_pair, scale.clone(), list(loss_history))


def learning_rate(step: int, niter: int, lr: float, lr_min: float, schedule: str) -> float:
    """DUSt3R's schedules: cosine or linear decay from ``lr`` to ``lr_min`` over ``niter`` steps."""
    t = step / niter
    if schedule == "cosine":
        return lr_min + (lr - lr_min) * (1 + math.cos(t * math.pi)) / 2
    return lr + (lr_min - lr) * t


EdgesLike = Union[Sequence[Union[PairEdge, Mapping]], EdgeStack]


def global_align(edges: EdgesLike, *, niter: int = 300, lr: float = 0.01, schedule: str = "cosine",
                 shared_focal: bool = False, init: str = "mst", lr_min: float = 1e-6, base_scale: float = 0.5,
                 conf_transform: str = "log", dist: str = "l1", min_conf: float = 3.0,
                 num_frames: Optional[int] = None, device: Optional[Union[str, torch.device]] = None) -> Reconstruction:
    """Align many pairwise predictions into one scene: per-frame depth, pose and focal.

    Args:
        edges: pairwise predictions, each a :class:`PairEdge` or a dict with ``i, j, pts_i [H, W, 3]``
            (view i in i's frame), ``pts_j [H, W, 3]`` (view j in i's frame), ``conf_i [H, W]``, ``conf_j [H, W]``;
            frames are numbered 0..N-1 and the pair graph must be connected (see :func:`make_pair_graph`).
        niter: Adam steps after the initialisation (0: return the initialisation).
        lr: peak learning rate; schedule: ``"cosine"`` or ``"linear"`` decay to ``lr_min``.
        shared_focal: one focal for all frames (one camera), else one per frame.
        init: ``"mst"`` (minimum spanning tree, DUSt3R's) or ``"identity"`` (every pose at the origin, depth 1, the
            focal of a 60 degree field of view; needs many more steps).
        base_scale, conf_transform, dist: see :class:`GlobalAligner`.
        min_conf: confidence threshold for the PnP fallback of the initialisation.
        num_frames: N, by default the largest frame index + 1.
        device: where to optimise (default: the edges' device).

    Returns:
        a :class:`Reconstruction` in camera 0's frame.

    Raises:
        ValueError, TypeError, KeyError, ShapeError: bad edges (see :func:`stack_edges`) or options.
    """
    check_choice(schedule, "schedule", SCHEDULES)
    check_choice(init, "init", INITS)
    if isinstance(niter, bool) or not isinstance(niter, int) or niter < 0:
        raise ValueError(f"niter must be a non-negative int, got {niter!r}")
    check_in_range(lr, "lr", low=0, low_inclusive=False)
    stack = stack_edges(edges, num_frames, device=torch.device(device) if device is not None else None)
    with torch.enable_grad():
        aligner = GlobalAligner(stack, shared_focal=shared_focal, base_scale=base_scale,
                                conf_transform=conf_transform, dist=dist)
        if init == "mst":
            scene = init_minimum_spanning_tree(stack, aligner.weight_i, aligner.weight_j, shared_focal=shared_focal,
                                               min_conf=min_conf)
            aligner.set_scene(scene.world_from_cam, scene.depth, scene.focal)
        with torch.no_grad():
            init_loss = float(aligner())
        history = optimise(aligner, niter=niter, lr=lr, lr_min=lr_min, schedule=schedule)
        with torch.no_grad():
            loss = float(aligner())
    return aligner.reconstruction(loss, init_loss, history)


def optimise(aligner: GlobalAligner, *, niter: int, lr: float, lr_min: float, schedule: str) -> List[float]:
    """Adam (betas 0.9, 0.9 as DUSt3R) on all of ``aligner``'s parameters; returns the loss at every step."""
    if niter == 0:
        return []
    optimizer = torch.optim.Adam(aligner.parameters(), lr=lr, betas=(0.9, 0.9))
    history = []
    for step in range(niter):
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(step, niter, lr, lr_min, schedule)
        optimizer.zero_grad(set_to_none=True)
        loss = aligner()
        loss.backward()
        optimizer.step()
        history.append(loss.detach())
    return [float(value) for value in history]
