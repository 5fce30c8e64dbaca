"""The backbone contract, for every registered tiny preset: it builds, runs on a small input, returns the toolkit's
conventions, keeps every output under attach_lora and attach_drm at init, and round-trips its state dict."""

import copy

import pytest
import torch

import geoadapt
from geoadapt.registry import BACKBONES

TINY_PRESETS = BACKBONES.names("*_tiny*")
TINY_ENCODER = "test_resnet"
"""timm's registered tiny ResNet for the DRM's encoder (real module names, 0.4 M parameters)."""


def small_images(model, batch: int = 1) -> torch.Tensor:
    """Frames of two by three patches: three views for a multi-view model, a pair otherwise."""
    views = 3 if model.multi_view else 2
    patch = model.patch_size
    return torch.rand(batch, views, 3, 2 * patch, 3 * patch)


@pytest.fixture(scope="module", params=TINY_PRESETS)
def preset(request):
    """``(name, model, images, outputs)``: the preset built once, its small input and its outputs on it."""
    torch.manual_seed(0)
    model = geoadapt.create_backbone(request.param)
    images = small_images(model)
    with torch.no_grad():
        outputs = model(images)
    return request.param, model, images, outputs


def test_every_family_has_a_tiny_preset():
    families = {geoadapt.create_backbone(name).family for name in TINY_PRESETS}
    assert {"dust3r", "mast3r", "pi3", "vggt"} <= families


def test_builds_in_eval_mode_and_names_itself(preset):
    name, model, _, _ = preset
    assert isinstance(model, geoadapt.GeometryBackbone) and not model.training
    assert model.preset == name and model.family and isinstance(model.config, dict)


def test_outputs_follow_the_conventions(preset):
    _, model, images, outputs = preset
    batch, views, _, height, width = images.shape
    assert outputs.points.shape == (batch, views, height, width, 3)
    assert outputs.conf.shape == (batch, views, height, width)
    assert torch.isfinite(outputs.points).all() and torch.isfinite(outputs.conf).all()
    assert (outputs.conf >= 1).all(), "confidences are >= 1 (aligners weight by their log)"
    if outputs.depth is not None:
        assert outputs.depth.shape == (batch, views, height, width) and torch.isfinite(outputs.depth).all()
    if outputs.world_from_cam is not None:
        assert outputs.world_from_cam.shape == (batch, views, 4, 4)
        bottom_row = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(batch, views, 4)
        torch.testing.assert_close(outputs.world_from_cam[:, :, 3], bottom_row)
    if outputs.intrinsics is not None:
        assert outputs.intrinsics.shape == (batch, views, 3, 3)


@pytest.mark.parametrize("attach", ["lora", "drm"])
def test_adapters_at_init_keep_every_output(preset, attach, assert_same_outputs):
    _, model, images, outputs = preset
    adapted = copy.deepcopy(model)
    if attach == "lora":
        geoadapt.attach_lora(adapted, rank=4)
    else:
        geoadapt.attach_drm(adapted, layers=1, encoder=TINY_ENCODER)
    with torch.no_grad():
        assert_same_outputs(adapted(images), outputs, atol=1e-6)


def test_state_dict_round_trips(preset, assert_same_outputs):
    name, model, images, outputs = preset
    torch.manual_seed(1)
    fresh = geoadapt.create_backbone(name)
    assert any(not torch.equal(a, b) for a, b in zip(fresh.state_dict().values(), model.state_dict().values()))
    fresh.load_state_dict(model.state_dict(), strict=True)
    with torch.no_grad():
        assert_same_outputs(fresh(images), outputs)
