"""``pretrained="bundled"``: the dust3r_mini weights shipped as package data load strictly, are not random, and
are better than a constant guess on held-out generic scenes with a confidence that still ranks pixels."""

import pytest
import torch

import geoadapt
from geoadapt.backbones.dust3r.presets import BUNDLED_WEIGHTS, bundled_weights_path
from geoadapt.data.synthetic import render_scene
from geoadapt.eval.evaluate import dataset_depth_cap
from geoadapt.eval.metrics import depth_metrics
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


HELD_OUT_SEEDS = range(100_000, 100_008)  # the pretraining scenes used seeds 0-4999 (recipe pretrain_mini)


@pytest.fixture(scope="module")
def bundled_on_held_out_scenes():
    """The bundled model's view-1 depth and confidence on 8 held-out generic-scene pairs, with the true depth."""
    scenes = [render_scene(seed, 128, 128, num_views=2) for seed in HELD_OUT_SEEDS]
    images = torch.stack([torch.from_numpy(scene.images).permute(0, 3, 1, 2) for scene in scenes])
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    with torch.no_grad():
        output = model(images)
    true_depth = torch.stack([torch.from_numpy(scene.depth[0]) for scene in scenes])
    return output.points[:, 0, ..., 2], output.conf[:, 0], true_depth


def test_bundled_depth_beats_a_constant_guess_on_held_out_generic_scenes(bundled_on_held_out_scenes):
    depth, _, true_depth = bundled_on_held_out_scenes
    cap = dataset_depth_cap("synthetic_scenes")
    model = depth_metrics(depth, true_depth, 1e-3, cap)["abs_rel"]
    constant = depth_metrics(torch.ones_like(true_depth), true_depth, 1e-3, cap)["abs_rel"]
    assert model < constant, f"bundled abs_rel {model:.3f} is no better than a constant depth ({constant:.3f})"


def test_bundled_confidence_ranks_pixels_instead_of_sitting_at_its_floor(bundled_on_held_out_scenes):
    # DUSt3R's confidence is 1 + exp(x); a model whose confidence collapsed to 1 everywhere makes the
    # ColonAdapter confidence-weighted loss the plain photometric one (the first bundled model did).
    _, confidence, _ = bundled_on_held_out_scenes
    above_floor = (confidence > 1.1).double().mean().item()
    assert above_floor > 0.1, f"only {above_floor:.1%} of pixels have confidence above 1.1"
