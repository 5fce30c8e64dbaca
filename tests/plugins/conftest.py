"""Fixtures of the plug-in tests: the real tiny presets (adapter tests), and synthetic scenes with ground truth: a
textured Lambertian plane seen by two cameras (objective tests)."""

from dataclasses import dataclass

import pytest
import torch

import geoadapt
from geoadapt.backbone_base import GeometryBackbone
from geoadapt.geometry import (
    axis_angle_to_matrix,
    depth_to_points,
    intrinsics_from_focal,
    pixel_grid,
    se3_from_rotation_translation,
    se3_inverse,
    transform_points,
)


@pytest.fixture
def dust3r_tiny() -> GeometryBackbone:
    """Random-init ``dust3r_tiny`` (2 encoder and 2 decoder blocks, linear heads, 64 x 64, 4 x 4 tokens)."""
    return geoadapt.create_backbone("dust3r_tiny")


@pytest.fixture
def images() -> torch.Tensor:
    return torch.rand(1, 2, 3, 64, 64)


def _texture(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """A smooth, band-limited RGB albedo on the plane (periods of roughly 6 to 20 pixels at the test sizes)."""
    channels = []
    for phase, (a, b, c) in enumerate(((13.0, 7.0, 21.0), (9.0, 17.0, 11.0), (19.0, 5.0, 15.0))):
        value = (0.5 + 0.2 * torch.sin(a * x + 1.3 * phase) * torch.cos(b * y)
                 + 0.15 * torch.sin(c * (x + y) + phase) + 0.1 * torch.cos(c * 0.7 * x - b * 1.3 * y))
        channels.append(value)
    return torch.stack(channels, dim=1).clamp(0.0, 1.0)


def render_plane(K: torch.Tensor, cam_from_world: torch.Tensor, height: int, width: int,
                 normal=(0.5, -0.3, 1.0), offset: float = 2.0):
    """Render the plane ``n . X = offset`` (world = camera 0) under constant light: (image [B,3,H,W], depth [B,H,W])."""
    batch = K.shape[0]
    normal = torch.tensor(normal, dtype=K.dtype)
    normal = normal / normal.norm()
    world_from_cam = se3_inverse(cam_from_world)
    rays = torch.ones(batch, height, width, 3, dtype=K.dtype)
    rays[..., :2] = pixel_grid(height, width, dtype=K.dtype)
    rays = rays @ torch.linalg.inv(K).transpose(1, 2)[:, None]  # z component stays 1: t along the ray is the depth
    rays_world = rays @ world_from_cam[:, None, :3, :3].transpose(-1, -2)
    centres = world_from_cam[:, :3, 3]
    depth = (offset - centres @ normal)[:, None, None] / (rays_world @ normal)
    points = centres[:, None, None, :] + depth[..., None] * rays_world
    image = _texture(points[..., 0], points[..., 1])
    return image, depth


@dataclass
class PlanePair:
    """Frames 0 and 1 of a plane, with K, the true cam1_from_cam0 and both depth maps."""

    image0: torch.Tensor
    image1: torch.Tensor
    depth0: torch.Tensor
    depth1: torch.Tensor
    K: torch.Tensor
    cam1_from_cam0: torch.Tensor


def make_pair(height: int = 64, width: int = 64, batch: int = 1, motion=(0.02, -0.03, 0.01, 0.1, 0.05, 0.01),
              dtype=torch.float32) -> PlanePair:
    K = intrinsics_from_focal(torch.full((batch,), 0.9 * width, dtype=dtype), height, width)
    motion = torch.tensor(motion, dtype=dtype).expand(batch, 6)
    cam1_from_cam0 = se3_from_rotation_translation(axis_angle_to_matrix(motion[:, :3]), motion[:, 3:])
    identity = torch.eye(4, dtype=dtype).expand(batch, 4, 4)
    image0, depth0 = render_plane(K, identity, height, width)
    image1, depth1 = render_plane(K, cam1_from_cam0, height, width)
    return PlanePair(image0, image1, depth0, depth1, K, cam1_from_cam0)


@pytest.fixture
def plane_pair():
    return make_pair


def consistent_point_maps(pair: PlanePair):
    """The four point maps of a bidirectional pass that agree exactly with the scene: (forward, reverse) [B,2,H,W,3]."""
    x00 = depth_to_points(pair.depth0, pair.K)
    x11 = depth_to_points(pair.depth1, pair.K)
    cam0_from_cam1 = se3_inverse(pair.cam1_from_cam0)
    x10 = transform_points(cam0_from_cam1, x11)
    x01 = transform_points(pair.cam1_from_cam0, x00)
    return torch.stack([x00, x10], dim=1), torch.stack([x11, x01], dim=1)


@pytest.fixture
def point_maps():
    return consistent_point_maps


def rigid_flow(points_on_grid: torch.Tensor, other_from_own: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Flow on the grid of ``points_on_grid`` [B,H,W,3] into the other frame: [B, 2, H, W] (dx, dy)."""
    from geoadapt.geometry import project

    uv, _ = project(transform_points(other_from_own, points_on_grid), K)
    height, width = points_on_grid.shape[1:3]
    return (uv - pixel_grid(height, width, dtype=uv.dtype)).permute(0, 3, 1, 2)


@pytest.fixture
def true_flow():
    return rigid_flow


TINY_ENCODER = {"encoder": "test_resnet"}
"""timm's registered tiny ResNet (real module names, 0.4 M parameters): fast affiliation nets for tests."""


@pytest.fixture
def tiny_encoder():
    return dict(TINY_ENCODER)
