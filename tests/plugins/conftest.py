"""A toy pair backbone with DUSt3R's module names and injection calls, for the adapter tests."""

from typing import Tuple

import pytest
import torch
from torch import nn

from geoadapt.backbone import GeometryBackbone, InjectionSite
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


@pytest.fixture(autouse=True)
def _one_thread():
    """Two threads on the shared 2-core machine spin against each other: the tiny models here run 10x faster on one."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def toy_backbone() -> ToyPairBackbone:
    model = ToyPairBackbone().eval()
    model.preset = "toy_pair"
    return model


@pytest.fixture
def images() -> torch.Tensor:
    return torch.rand(1, 2, 3, 64, 64)


@pytest.fixture
def no_sites_backbone() -> NoSitesBackbone:
    return NoSitesBackbone()
