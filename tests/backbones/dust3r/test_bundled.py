"""``pretrained="bundled"``: the dust3r_mini weights shipped as package data load strictly and are not random."""

import pytest
import torch

import geoadapt
from geoadapt.backbones.dust3r.presets import BUNDLED_WEIGHTS, bundled_weights_path
from geoadapt.weights import CheckpointError


def test_bundled_dust3r_mini_loads_trained_weights():
    path = bundled_weights_path("dust3r_mini")
    assert path.stat().st_size <= 30 * 2**20  # the size limit for shipped weights
    bundled = geoadapt.create_backbone("dust3r_mini", pretrained="bundled")
    random = geoadapt.create_backbone("dust3r_mini")
    assert bundled.preset == "dust3r_mini" and bundled.token_grid(128, 128) == (8, 8)
    trained, fresh = dict(bundled.named_parameters()), dict(random.named_parameters())
    assert trained.keys() == fresh.keys()
    assert not torch.equal(trained["downstream_head1.proj.weight"], fresh["downstream_head1.proj.weight"])
    with torch.no_grad():
        output = bundled.eval()(torch.rand(1, 2, 3, 128, 128))
    assert torch.isfinite(output.points).all() and (output.conf >= 1).all()


def test_bundled_is_refused_for_presets_without_weights():
    assert "dust3r_tiny" not in BUNDLED_WEIGHTS
    with pytest.raises(CheckpointError, match="ships no bundled weights.*dust3r_mini"):
        geoadapt.create_backbone("dust3r_tiny", pretrained="bundled")
