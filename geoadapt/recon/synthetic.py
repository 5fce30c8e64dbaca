"""Synthetic pairwise predictions with a known exact solution, for tests and benchmarks of global alignment.

Every frame sees a smooth random surface (a depth map made of a few low-frequency waves) from a known pose on a
smooth trajectory, with a known focal. Each edge (i, j) holds both frames' points in i's frame as a pair model
would predict them: multiplied by an unknown per-pair scale, view j's points displaced by a small per-pair pose
error, Gaussian noise proportional to depth, and a fraction of outlier pixels with large errors and low
confidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import torch

from ..geometry import (axis_angle_to_matrix, depth_to_points, intrinsics_from_focal, rotation_angle,
                        se3_from_rotation_translation, se3_inverse, transform_points, umeyama)
from .edges import PairEdge

__all__ = ["SyntheticScene", "synthetic_scene"]


@dataclass
class SyntheticScene:
    """Ground truth and the noisy edges generated from it.

    Attributes:
        world_from_cam: ``[N, 4, 4]``; focal: ``[N]``; depth: ``[N, H, W]``; points: ``[N, H, W, 3]`` (world).
        edges: the pairwise predictions, one per requested pair.
    """

    world_from_cam: torch.Tensor
    focal: torch.Tensor
    depth: torch.Tensor
    points: torch.Tensor
    edges: List[PairEdge]

    def errors(self, world_from_cam: torch.Tensor, depth: torch.Tensor, focal: torch.Tensor,
               points: torch.Tensor) -> Dict[str, float]:
        """Errors of an estimate against the ground truth, after the Sim(3) that best maps its world points
        ``[N, H, W, 3]`` onto the true ones (Umeyama over every pixel; camera centres alone leave the rotation about
        a straight trajectory free).

        Returns:
            ``ate`` (mean camera-centre error relative to the trajectory's length), ``rot_deg`` (mean rotation error,
            degrees), ``depth_abs_rel`` (mean |s d - d*| / d* with the Sim(3) scale s, one for all frames),
            ``points_rel`` (mean point error relative to depth), ``focal_rel`` (mean |f - f*| / f*).
        """
        world_from_cam, depth, focal, points = (x.detach().cpu().float() for x in (world_from_cam, depth, focal, points))
        scale, rotation, translation = umeyama(points.reshape(1, -1, 3), self.points.reshape(1, -1, 3))
        true_centres = self.world_from_cam[:, :3, 3]
        centres = scale[0] * world_from_cam[:, :3, 3] @ rotation[0].T + translation[0]
        length = (true_centres[1:] - true_centres[:-1]).norm(dim=-1).sum()
        aligned_points = scale[0] * points @ rotation[0].T + translation[0]
        relative = (rotation[0] @ world_from_cam[:, :3, :3]).transpose(1, 2) @ self.world_from_cam[:, :3, :3]
        return {
            "ate": float((centres - true_centres).norm(dim=-1).mean() / length),
            "rot_deg": float(torch.rad2deg(rotation_angle(relative)).mean()),
            "depth_abs_rel": float(((scale[0] * depth - self.depth).abs() / self.depth).mean()),
            "points_rel": float(((aligned_points - self.points).norm(dim=-1) / self.depth).mean()),
            "focal_rel": float(((focal - self.focal).abs() / self.focal).mean()),
        }


def _smooth_depth(num_frames: int, height: int, width: int, generator: torch.Generator) -> torch.Tensor:
    """``[N, H, W]`` depths in about [1.5, 4.5]: a tilted plane plus three random low-frequency waves."""
    v, u = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
    depth = 3.0 + 0.5 * torch.rand(num_frames, 1, 1, generator=generator) * u \
        + 0.5 * torch.rand(num_frames, 1, 1, generator=generator) * v
    for _ in range(3):
        frequency = 1 + 2 * torch.rand(num_frames, 2, 1, 1, generator=generator)
        phase = 2 * math.pi * torch.rand(num_frames, 1, 1, generator=generator)
        amplitude = 0.3 * torch.rand(num_frames, 1, 1, generator=generator)
        depth = depth + amplitude * torch.sin(frequency[:, 0] * u * math.pi + frequency[:, 1] * v * math.pi + phase)
    return depth


def _point_noise(size: Tuple[int, int], outlier_fraction: float, generator: torch.Generator) -> torch.Tensor:
    """``[1, 4, H, W, 3]`` the draws of one point map: Gaussian noise, outlier mask and noise, confidence jitter
    (the last three broadcast along the final axis)."""
    gaussian = torch.randn(size + (3,), generator=generator)
    outlier = (torch.rand(size, generator=generator) < outlier_fraction).float()
    outlier_noise = 30 * torch.randn(size + (3,), generator=generator)
    jitter = 0.1 * torch.rand(size, generator=generator)
    return torch.stack((gaussian, outlier[..., None].expand(size + (3,)), outlier_noise,
                        jitter[..., None].expand(size + (3,))))[None]


def _corrupt(points: torch.Tensor, gaussian: torch.Tensor, outlier: torch.Tensor, outlier_noise: torch.Tensor,
             jitter: torch.Tensor, noise: float) -> Tuple[torch.Tensor, torch.Tensor]:
    """Noisy points ``[E, H, W, 3]`` and their confidence ``[E, H, W]`` (high where the noise is small)."""
    gaussian = torch.where(outlier > 0, outlier_noise, gaussian)
    error = gaussian.square().sum(-1)
    conf = 1 + 5 * torch.exp(-error / 3) + jitter[..., 0]
    return points + noise * points[..., 2:3] * gaussian, conf


def synthetic_scene(num_frames: int, pairs: Sequence[Tuple[int, int]], *, height: int = 32, width: int = 48,
                    focal: float = 40.0, noise: float = 0.01, pair_pose_noise: float = 0.01,
                    outlier_fraction: float = 0.05, seed: int = 0) -> SyntheticScene:
    """A known scene and noisy pairwise predictions of it.

    Args:
        num_frames: N frames along a smooth trajectory (step about 0.15 per frame, a few degrees of rotation).
        pairs: the ``(i, j)`` edges to generate (e.g. from :func:`make_pair_graph`).
        height, width: image size; focal: the true focal in pixels (all frames).
        noise: standard deviation of the point noise, relative to depth.
        pair_pose_noise: standard deviation of each pair's pose error on view j (radians, and relative units of the
            camera step for the translation).
        outlier_fraction: fraction of pixels of each point map displaced by about 30 % of depth, with
            confidence near 1 (DUSt3R's lowest), while inliers have confidence about 1 + 5 exp(-|noise|^2).
        seed: for the random generator.
    """
    generator = torch.Generator().manual_seed(seed)
    n = num_frames
    t = torch.arange(n, dtype=torch.float32)
    # A gently curving forward-and-sideways path; rotations wander by a few degrees per frame.
    centres = torch.stack((0.15 * t, 0.3 * torch.sin(0.2 * t), 0.05 * t), dim=-1)
    axis_angles = torch.cumsum(0.03 * torch.randn(n, 3, generator=generator), dim=0)
    world_from_cam = se3_from_rotation_translation(axis_angle_to_matrix(axis_angles), centres)
    depth = _smooth_depth(n, height, width, generator)
    focals = torch.full((n,), float(focal))
    cam_points = depth_to_points(depth, intrinsics_from_focal(focals, height, width))
    world_points = transform_points(world_from_cam, cam_points)
    cam_from_world = se3_inverse(world_from_cam)

    # Random draws per edge in a fixed order; the geometry is then computed for all edges at once.
    draws = []
    for _ in pairs:
        rotation_error = pair_pose_noise * torch.randn(1, 3, generator=generator)
        translation_error = 0.15 * pair_pose_noise * torch.randn(1, 3, generator=generator)
        scale = torch.exp(0.5 * torch.randn((), generator=generator))
        draws.append((rotation_error, translation_error, scale,
                      _point_noise((height, width), outlier_fraction, generator),
                      _point_noise((height, width), outlier_fraction, generator)))
    if not draws:
        return SyntheticScene(world_from_cam, focals, depth, world_points, [])
    rotation_error, translation_error, scale, noise_i, noise_j = (
        torch.cat(parts) if parts[0].dim() else torch.stack(parts) for parts in zip(*draws))
    first = torch.tensor([i for i, _ in pairs])
    second = torch.tensor([j for _, j in pairs])
    pose_error = se3_from_rotation_translation(axis_angle_to_matrix(rotation_error), translation_error)
    j_in_i = transform_points(pose_error @ cam_from_world[first], world_points[second])
    scale = scale.view(-1, 1, 1, 1)
    pts_i, conf_i = _corrupt(cam_points[first], *noise_i.unbind(1), noise)
    pts_j, conf_j = _corrupt(j_in_i, *noise_j.unbind(1), noise)
    edges = [PairEdge(i, j, *tensors) for (i, j), *tensors in
             zip(pairs, scale * pts_i, scale * pts_j, conf_i, conf_j)]
    return SyntheticScene(world_from_cam, focals, depth, world_points, edges)
