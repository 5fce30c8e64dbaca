"""attach_drm: the official six injections, no output change at attach, one prefix, local weights only."""

import logging

import pytest
import timm
import torch

import geoadapt
from geoadapt.plugins.drm import DRM_FUSIONS, DetailRestorationModule

DOCUMENTED_PARAMETERS_AT_768 = {"zero_conv": 590_592, "cbam": 702_197, "feature_exchange": 4_729_344}


@pytest.mark.parametrize("fusion", sorted(DOCUMENTED_PARAMETERS_AT_768))
def test_attach_leaves_every_output_unchanged(toy_backbone, images, fusion):
    expected = toy_backbone(images)
    model = geoadapt.attach_drm(toy_backbone, fusion=fusion)
    assert model is toy_backbone
    out = model(images)
    torch.testing.assert_close(out.points, expected.points, atol=1e-6, rtol=0)
    torch.testing.assert_close(out.conf, expected.conf, atol=1e-6, rtol=0)


def test_base_keys_unchanged_and_drm_under_one_prefix(toy_backbone):
    base = {key: value.clone() for key, value in toy_backbone.state_dict().items()}
    model = geoadapt.attach_drm(toy_backbone)
    state = model.state_dict()
    added = set(state) - set(base)
    assert set(base) <= set(state) and all(torch.equal(state[k], v) for k, v in base.items())
    assert added and all(key.startswith("drm.") for key in added)
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    assert trainable == {name for name, _ in model.named_parameters() if name.startswith("drm.")}


def test_layers_5_is_the_official_wiring(toy_backbone):
    model = geoadapt.attach_drm(toy_backbone, layers=5)
    assert model.drm.schedule == {"decoder_embed": 0, "dec_blocks.0": 1, "dec_blocks.1": 2, "dec_blocks.2": 3,
                                  "dec_blocks.3": 4, "dec_blocks.4": 4}
    assert len(model.drm.levels) == 5 and len(model.drm.fusions) == 6
    assert model.drm.encoder.feature_info.channels() == [64, 64, 128, 256, 512]
    assert model.drm.encoder.feature_info.reduction() == [2, 4, 8, 16, 32]


def test_explicit_layers_and_fewer_levels(toy_backbone):
    model = geoadapt.attach_drm(toy_backbone, layers=[0, 3])
    assert model.drm.schedule == {"decoder_embed": 0, "dec_blocks.0": 1, "dec_blocks.3": 2}
    assert len(model.drm.levels) == 3  # levels that no site reads are not built


def test_levels_are_pooled_to_the_actual_token_grid(toy_backbone):
    geoadapt.attach_drm(toy_backbone)
    levels = toy_backbone.drm.encode(torch.rand(2, 3, 48, 80), toy_backbone.token_grid(48, 80))
    assert [tuple(level.shape) for level in levels] == [(2, 24, 6, 10)] * 5


def test_both_streams_share_the_weights_and_training_reaches_both_decoders(toy_backbone, images):
    model = geoadapt.attach_drm(toy_backbone)
    out = model(images)
    (out.points[:, 0].square().mean() + out.points[:, 1].abs().mean()).backward()
    grad = model.drm.fusions["1"].out.weight.grad
    assert grad is not None and grad.abs().sum() > 0
    before = out.points.detach()
    torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=1.0).step()
    after = model(images).points
    assert not torch.allclose(after[:, 0], before[:, 0]) and not torch.allclose(after[:, 1], before[:, 1])


@pytest.mark.parametrize("fusion, count", sorted(DOCUMENTED_PARAMETERS_AT_768.items()))
def test_fusion_parameter_counts_are_as_documented(fusion, count):
    assert sum(p.numel() for p in DRM_FUSIONS.get(fusion)(768).parameters()) == count


def test_encoder_weights_come_from_a_local_file(toy_backbone, tmp_path, caplog):
    reference = timm.create_model("resnet18")
    torch.save(reference.state_dict(), tmp_path / "resnet18.pth")
    with caplog.at_level(logging.WARNING):
        geoadapt.attach_drm(toy_backbone, encoder_weights=tmp_path / "resnet18.pth")
    assert "random init" not in caplog.text
    assert torch.equal(toy_backbone.drm.encoder.conv1.weight, reference.conv1.weight)
    assert torch.equal(toy_backbone.drm.encoder.layer4[1].bn2.running_var, reference.layer4[1].bn2.running_var)


def test_random_init_warns(toy_backbone, caplog):
    with caplog.at_level(logging.WARNING):
        geoadapt.attach_drm(toy_backbone)
    assert "random init" in caplog.text


@pytest.mark.parametrize("layers, message", [(0, r"1\.\.6"), (7, r"1\.\.6"), ([2, 6], r"0\.\.5"), ([], "empty"),
                                             (None, "got None")])
def test_layers_out_of_range_names_the_valid_range(toy_backbone, layers, message):
    with pytest.raises(ValueError, match=message):
        geoadapt.attach_drm(toy_backbone, layers=layers)


def test_bad_input_errors(toy_backbone, no_sites_backbone, tmp_path):
    with pytest.raises(ValueError, match="no injection sites"):
        geoadapt.attach_drm(no_sites_backbone)
    with pytest.raises(ValueError, match="zero_conv"):
        geoadapt.attach_drm(toy_backbone, fusion="zero_cnv")
    with pytest.raises(FileNotFoundError, match="never downloads"):
        geoadapt.attach_drm(toy_backbone, encoder_weights=tmp_path / "missing.pth")
    geoadapt.attach_drm(toy_backbone)
    with pytest.raises(ValueError, match="attached to this ToyPairBackbone already"):
        geoadapt.attach_drm(toy_backbone)
    assert isinstance(toy_backbone.drm, DetailRestorationModule)
