"""attach_drm: the official six injections, no output change at attach, one prefix, local weights only."""

import logging

import pytest
import timm
import torch

import geoadapt
from geoadapt.plugins.drm import DRM_FUSIONS, DetailRestorationModule

DOCUMENTED_PARAMETERS_AT_768 = {"zero_conv": 590_592, "cbam": 702_197, "feature_exchange": 4_729_344}


@pytest.mark.parametrize("fusion", sorted(DOCUMENTED_PARAMETERS_AT_768))
def test_attach_leaves_every_output_unchanged(dust3r_tiny, images, fusion):
    expected = dust3r_tiny(images)
    model = geoadapt.attach_drm(dust3r_tiny, layers=2, fusion=fusion)
    assert model is dust3r_tiny
    out = model(images)
    torch.testing.assert_close(out.points, expected.points, atol=1e-6, rtol=0)
    torch.testing.assert_close(out.conf, expected.conf, atol=1e-6, rtol=0)


def test_base_keys_unchanged_and_drm_under_one_prefix(dust3r_tiny):
    base = {key: value.clone() for key, value in dust3r_tiny.state_dict().items()}
    model = geoadapt.attach_drm(dust3r_tiny, layers=2)
    state = model.state_dict()
    added = set(state) - set(base)
    assert set(base) <= set(state) and all(torch.equal(state[k], v) for k, v in base.items())
    assert added and all(key.startswith("drm.") for key in added)
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    assert trainable == {name for name, _ in model.named_parameters() if name.startswith("drm.")}


def test_layers_5_is_the_official_wiring():
    model = geoadapt.attach_drm(geoadapt.create_backbone("dust3r_tiny_dpt"), layers=5)
    assert model.drm.schedule == {"decoder_embed": 0, "dec_blocks.0": 1, "dec_blocks.1": 2, "dec_blocks.2": 3,
                                  "dec_blocks.3": 4, "dec_blocks.4": 4}
    assert len(model.drm.levels) == 5 and len(model.drm.fusions) == 6
    assert model.drm.encoder.feature_info.channels() == [64, 64, 128, 256, 512]
    assert model.drm.encoder.feature_info.reduction() == [2, 4, 8, 16, 32]


def test_explicit_layers_and_fewer_levels(dust3r_tiny):
    model = geoadapt.attach_drm(dust3r_tiny, layers=[1])
    assert model.drm.schedule == {"decoder_embed": 0, "dec_blocks.1": 1}
    assert len(model.drm.levels) == 2  # levels that no site reads are not built
    assert model.drm.encoder.feature_info.channels() == [64, 64] and not hasattr(model.drm.encoder, "layer2")


def test_levels_are_pooled_to_the_actual_token_grid(dust3r_tiny):
    geoadapt.attach_drm(dust3r_tiny, layers=2)
    levels = dust3r_tiny.drm.encode(torch.rand(2, 3, 48, 80), dust3r_tiny.token_grid(48, 80))
    assert [tuple(level.shape) for level in levels] == [(2, 64, 3, 5)] * 3


@pytest.mark.parametrize("fusion", sorted(DOCUMENTED_PARAMETERS_AT_768))
def test_both_streams_share_the_weights_and_training_reaches_both_decoders(dust3r_tiny, images, fusion):
    model = geoadapt.attach_drm(dust3r_tiny, layers=2, fusion=fusion)
    out = model(images)
    (out.points[:, 0].square().mean() + out.points[:, 1].abs().mean()).backward()
    grads = [p.grad for p in model.drm.fusions["1"].parameters()]
    assert any(grad is not None and grad.abs().sum() > 0 for grad in grads)
    before = out.points.detach()
    torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=1.0).step()
    after = model(images).points
    assert not torch.allclose(after[:, 0], before[:, 0]) and not torch.allclose(after[:, 1], before[:, 1])


def test_both_orders_in_one_batch_match_two_passes(dust3r_tiny, images, assert_same_outputs):
    model = geoadapt.attach_drm(dust3r_tiny, layers=2)
    untrained = model(images).points
    with torch.no_grad():
        for fusion in model.drm.fusions.values():
            fusion.out.weight.normal_(0, 0.1)
    assert not torch.allclose(model(images).points, untrained)
    encoded = []
    model.drm.encoder.register_forward_hook(lambda module, args, output: encoded.append(args[0].shape[0]))
    forward, reverse = model.forward_both_orders(images)
    assert sum(encoded) == images.shape[0] * 2  # the ResNet sees each image once, not once per order
    assert_same_outputs(forward, model(images), atol=1e-5)
    assert_same_outputs(reverse, model(images.flip(1)), atol=1e-5)


@pytest.mark.parametrize("fusion, count", sorted(DOCUMENTED_PARAMETERS_AT_768.items()))
def test_fusion_parameter_counts_are_as_documented(fusion, count):
    assert sum(p.numel() for p in DRM_FUSIONS.get(fusion)(768).parameters()) == count


def test_encoder_weights_come_from_a_local_file(dust3r_tiny, tmp_path, caplog):
    reference = timm.create_model("resnet18")
    torch.save(reference.state_dict(), tmp_path / "resnet18.pth")
    with caplog.at_level(logging.WARNING):
        geoadapt.attach_drm(dust3r_tiny, layers=2, encoder_weights=tmp_path / "resnet18.pth")
    assert "random weights" not in caplog.text
    assert torch.equal(dust3r_tiny.drm.encoder.conv1.weight, reference.conv1.weight)
    assert torch.equal(dust3r_tiny.drm.encoder.layer2[1].bn2.running_var, reference.layer2[1].bn2.running_var)


def test_torchvision_weights_in_safetensors_load_as_well(dust3r_tiny, tmp_path):
    import torchvision
    from safetensors.torch import save_file

    reference = torchvision.models.resnet18(weights=None)  # torchvision's own layout, as its ImageNet files have
    save_file(reference.state_dict(), str(tmp_path / "resnet18_torchvision.safetensors"))
    geoadapt.attach_drm(dust3r_tiny, layers=2, encoder_weights=tmp_path / "resnet18_torchvision.safetensors")
    # layers=2 builds the ResNet up to the levels it uses (layer2): its last block is compared.
    assert torch.equal(dust3r_tiny.drm.encoder.layer2[1].conv2.weight, reference.layer2[1].conv2.weight)


def test_random_init_warns(dust3r_tiny, caplog, monkeypatch):
    from geoadapt.plugins import encoders

    monkeypatch.setattr(encoders, "_warned", set())  # once per process: forget earlier tests' warnings
    with caplog.at_level(logging.WARNING):
        geoadapt.attach_drm(dust3r_tiny, layers=2)
    assert "starts from random weights" in caplog.text


@pytest.mark.parametrize("layers, message", [(0, r"1\.\.2"), (3, r"1\.\.2"), ([0, 2], r"0\.\.1"), ([], "empty"),
                                             (None, "got None")])
def test_layers_out_of_range_names_the_valid_range(dust3r_tiny, layers, message):
    with pytest.raises(ValueError, match=message):
        geoadapt.attach_drm(dust3r_tiny, layers=layers)


def test_bad_input_errors(dust3r_tiny, tmp_path):
    with pytest.raises(ValueError, match="no injection sites"):
        geoadapt.attach_drm(geoadapt.GeometryBackbone())  # the base class declares none
    with pytest.raises(ValueError, match="zero_conv"):
        geoadapt.attach_drm(dust3r_tiny, layers=2, fusion="zero_cnv")
    with pytest.raises(FileNotFoundError, match="never downloads"):
        geoadapt.attach_drm(dust3r_tiny, layers=2, encoder_weights=tmp_path / "missing.pth")
    geoadapt.attach_drm(dust3r_tiny, layers=2)
    with pytest.raises(ValueError, match="attached to this Dust3rBackbone already"):
        geoadapt.attach_drm(dust3r_tiny, layers=2)
    assert isinstance(dust3r_tiny.drm, DetailRestorationModule)
