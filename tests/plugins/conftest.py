"""Fixtures of the adapter tests: the real tiny DUSt3R preset, and a backbone without injection sites."""

import pytest
import torch
from torch import nn

import geoadapt
from geoadapt.backbone import GeometryBackbone


class NoSitesBackbone(GeometryBackbone):
    family = "dust3r"

    def __init__(self) -> None:
        super().__init__()
        self.enc_blocks = nn.ModuleList([nn.Linear(8, 8)])


@pytest.fixture
def dust3r_tiny() -> GeometryBackbone:
    """Random-init ``dust3r_tiny`` (2 encoder and 2 decoder blocks, linear heads, 64 x 64, 4 x 4 tokens)."""
    return geoadapt.create_backbone("dust3r_tiny")


@pytest.fixture
def images() -> torch.Tensor:
    return torch.rand(1, 2, 3, 64, 64)


@pytest.fixture
def no_sites_backbone() -> NoSitesBackbone:
    return NoSitesBackbone()


def _assert_same_outputs(actual, expected, atol: float = 0.0) -> None:
    """Every tensor field of two GeometryOutputs agrees to ``atol`` (infinities in the same places)."""
    for name, value in vars(expected).items():
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(getattr(actual, name), value, atol=atol, rtol=0, msg=lambda m: f"{name}: {m}")


@pytest.fixture
def assert_same_outputs():
    return _assert_same_outputs


# (preset, images, layers): the real tiny presets of both families, with the official layers=5 wiring.
REAL_PRESETS = {
    "dust3r_tiny_dpt": (lambda: torch.rand(1, 2, 3, 64, 64), 5),
    "vggt_tiny": (lambda: torch.rand(1, 3, 3, 28, 42), 5),
}


@pytest.fixture(params=sorted(REAL_PRESETS))
def real_preset(request):
    """``(model, images, layers)`` for each family's tiny preset."""
    make_images, layers = REAL_PRESETS[request.param]
    return geoadapt.create_backbone(request.param), make_images(), layers
