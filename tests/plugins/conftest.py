"""Fixtures of the plug-in tests: a toy pair backbone with DUSt3R's module names and injection calls (adapter
tests), and synthetic scenes with ground truth: a textured Lambertian plane seen by two cameras (objective tests)."""

from dataclasses import dataclass
from typing import Tuple

import pytest
import torch
from torch import nn

from geoadapt.backbone import GeometryBackbone, InjectionSite
from geoadapt.geometry import (
    axis_angle_to_matrix,
    depth_to_points,
    intrinsics_from_focal,
    pixel_grid,
    se3_from_rotation_translation,
    se3_inverse,
    transform_points,
)
from geoadapt.output import GeometryOutput


class ToyBlock(nn.Module):
    def __init__(self, dim: int, cross: bool) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = nn.Module()
        self.attn.qkv = nn.Linear(dim, 3 * dim)
        self.attn.proj = nn.Linear(dim, dim)
        if cross:
            self.cross_attn = nn.Module()
            for name in ("projq", "projk", "projv", "proj"):
                setattr(self.cross_attn, name, nn.Linear(dim, dim))
        self.mlp = nn.Module()
        self.mlp.fc1 = nn.Linear(dim, 2 * dim)
        self.mlp.fc2 = nn.Linear(2 * dim, dim)

    def forward(self, x: torch.Tensor, other: torch.Tensor = None) -> torch.Tensor:
        q, k, v = self.attn.qkv(self.norm1(x)).chunk(3, dim=-1)
        x = x + self.attn.proj(torch.softmax(q @ k.transpose(1, 2), -1) @ v)
        if other is not None:
            q, k, v = self.cross_attn.projq(x), self.cross_attn.projk(other), self.cross_attn.projv(other)
            x = x + self.cross_attn.proj(torch.softmax(q @ k.transpose(1, 2), -1) @ v)
        return x + self.mlp.fc2(torch.relu(self.mlp.fc1(x)))


class ToyPairBackbone(GeometryBackbone):
    """Encoder, ``decoder_embed``, two decoders and two heads named as DUSt3R's; sites as DUSt3R's."""

    family = "dust3r"

    def __init__(self, enc_dim: int = 32, dec_dim: int = 24, enc_depth: int = 2, dec_depth: int = 6) -> None:
        super().__init__()
        self.config = {"enc_dim": enc_dim, "dec_dim": dec_dim, "enc_depth": enc_depth, "dec_depth": dec_depth}
        self.patch_embed = nn.Conv2d(3, enc_dim, 8, stride=8)
        self.enc_blocks = nn.ModuleList([ToyBlock(enc_dim, cross=False) for _ in range(enc_depth)])
        self.decoder_embed = nn.Linear(enc_dim, dec_dim)
        self.dec_blocks = nn.ModuleList([ToyBlock(dec_dim, cross=True) for _ in range(dec_depth)])
        self.dec_blocks2 = nn.ModuleList([ToyBlock(dec_dim, cross=True) for _ in range(dec_depth)])
        self.downstream_head1 = nn.Linear(dec_dim, 4 * 64)
        self.downstream_head2 = nn.Linear(dec_dim, 4 * 64)

    @property
    def patch_size(self) -> int:
        return 8

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        dim = self.config["dec_dim"]
        return (InjectionSite(0, "decoder_embed", dim, None),
                *(InjectionSite(i + 1, f"dec_blocks.{i}", dim, i) for i in range(self.config["dec_depth"])))

    def _head(self, head: nn.Linear, tokens: torch.Tensor, grid: Tuple[int, int]) -> torch.Tensor:
        batch, (h, w) = tokens.shape[0], grid
        out = head(tokens).view(batch, h, w, 8, 8, 4).permute(0, 1, 3, 2, 4, 5).reshape(batch, 8 * h, 8 * w, 4)
        return out

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        batch = images.shape[0]
        grid = self.token_grid(*images.shape[-2:])
        tokens = self.patch_embed(images.flatten(0, 1) * 2 - 1).flatten(2).transpose(1, 2)
        for block in self.enc_blocks:
            tokens = block(tokens)
        x1, x2 = self.decoder_embed(tokens).unflatten(0, (batch, 2)).unbind(1)
        streams = (self.encode_for_injection(images[:, 0]), self.encode_for_injection(images[:, 1]))
        sites = self.injection_sites()
        x1, x2 = self.inject(sites[0], x1, streams[0], 0), self.inject(sites[0], x2, streams[1], 1)
        for index, (block1, block2) in enumerate(zip(self.dec_blocks, self.dec_blocks2)):
            x1, x2 = block1(x1, x2), block2(x2, x1)
            x1 = self.inject(sites[index + 1], x1, streams[0], 0)
            x2 = self.inject(sites[index + 1], x2, streams[1], 1)
        out = torch.stack([self._head(self.downstream_head1, x1, grid), self._head(self.downstream_head2, x2, grid)], 1)
        return GeometryOutput(points=out[..., :3], conf=1 + out[..., 3].exp())


class NoSitesBackbone(GeometryBackbone):
    family = "dust3r"

    def __init__(self) -> None:
        super().__init__()
        self.enc_blocks = nn.ModuleList([ToyBlock(8, cross=False)])


@pytest.fixture
def toy_backbone() -> ToyPairBackbone:
    model = ToyPairBackbone().eval()
    model.preset = "toy_pair"
    return model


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
                 normal=(0.15, -0.1, 1.0), offset: float = 2.0):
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
