"""Loading DUSt3R checkpoints: official .pth, safetensors, Hugging Face folders and cache, refusals, misfits."""

import argparse
import json
import os

import pytest
import torch
from safetensors.torch import save_file, save_model

import geoadapt
from geoadapt.backbones.dust3r.loading import complete_state_dict
from geoadapt.weights import CheckpointError

TINY_STRING = ("AsymmetricCroCo3DStereo(pos_embed='RoPE100', patch_embed_cls='ManyAR_PatchEmbed', img_size=(64, 64), "
               "head_type='linear', output_mode='pts3d', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), "
               "enc_embed_dim=96, enc_depth=2, enc_num_heads=4, dec_embed_dim=64, dec_depth=2, dec_num_heads=4)")


@pytest.fixture(scope="module")
def source():
    torch.manual_seed(1)
    model = geoadapt.create_backbone("dust3r_tiny")
    with torch.no_grad():  # distinct decoders, so a swapped or copied decoder would show
        for parameter in model.dec_blocks2.parameters():
            parameter.add_(0.01 * torch.randn_like(parameter))
    images = torch.rand(1, 2, 3, 32, 48)
    with torch.no_grad():
        expected = model(images).points
    return model, images, expected


def _same_predictions(model, source):
    _, images, expected = source
    with torch.no_grad():
        assert torch.equal(model(images).points, expected)


def _official_pth(path, state_dict, model_string=TINY_STRING):
    args = argparse.Namespace(model=model_string, lr=1e-4, batch_size=8, output_dir="out")
    torch.save({"model": state_dict, "args": args, "epoch": 3}, path)
    return path


def test_official_pth_builds_the_described_model(tmp_path, source):
    path = _official_pth(tmp_path / "checkpoint-best.pth", source[0].state_dict())
    model = geoadapt.create_backbone("dust3r", pretrained=str(path))
    assert model.preset == "dust3r_tiny" and not model.training
    _same_predictions(model, source)
    _same_predictions(geoadapt.create_backbone("dust3r_tiny", pretrained=path), source)


def test_preset_mismatch_names_the_preset_that_fits(tmp_path, source):
    path = _official_pth(tmp_path / "tiny.pth", source[0].state_dict())
    with pytest.raises(CheckpointError, match=r"does not fit preset 'dust3r_mini'.*enc_embed_dim.*fits preset "
                                              r"'dust3r_tiny'"):
        geoadapt.create_backbone("dust3r_mini", pretrained=path)


def test_code_running_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    path = tmp_path / "evil.pth"
    torch.save({"model": {}, "args": Exploit()}, path)
    for name in ("dust3r", "dust3r_tiny"):
        with pytest.raises(CheckpointError, match="refused to load"):
            geoadapt.create_backbone(name, pretrained=path)
    assert not marker.exists()


def test_non_literal_constructor_string_is_refused(tmp_path, source):
    path = _official_pth(tmp_path / "bad.pth", source[0].state_dict(),
                         "AsymmetricCroCo3DStereo(enc_depth=__import__('os').getpid())")
    with pytest.raises(CheckpointError, match="args.model argument 'enc_depth' is not a literal"):
        geoadapt.create_backbone("dust3r", pretrained=path)


def _hf_folder(folder, model):
    """What PyTorchModelHubMixin.save_pretrained writes: config.json (Infinity tokens, lists) + model.safetensors."""
    folder.mkdir(parents=True)
    config = {**model.config, "landscape_only": False}
    for name in ("mask_ratio", "freeze", "mlp_ratio", "norm_im2_in_dec"):  # only the explicit arguments
        config.pop(name)
    (folder / "config.json").write_text(json.dumps(config))
    assert "Infinity" in (folder / "config.json").read_text()
    save_model(model, str(folder / "model.safetensors"))
    return folder


def test_hugging_face_folder_and_cache(tmp_path, source, monkeypatch):
    folder = _hf_folder(tmp_path / "folder", source[0])
    _same_predictions(geoadapt.create_backbone("dust3r", pretrained=folder), source)
    _same_predictions(geoadapt.create_backbone("dust3r_tiny", pretrained=str(folder)), source)
    cache = tmp_path / "hub"
    _hf_folder(cache / "models--someone--tiny-dust3r" / "snapshots" / "0123abcd", source[0])
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    _same_predictions(geoadapt.create_backbone("dust3r", pretrained="someone/tiny-dust3r"), source)
    with pytest.raises(CheckpointError, match="never downloads"):
        geoadapt.create_backbone("dust3r", pretrained="someone/absent")


def test_bare_safetensors_needs_head_counts_the_shapes_cannot_tell(tmp_path, source):
    path = tmp_path / "weights.safetensors"
    save_file(source[0].state_dict(), str(path))
    with pytest.raises(CheckpointError, match="enc_embed_dim=96 is not a multiple of 64: pass enc_num_heads"):
        geoadapt.create_backbone("dust3r", pretrained=path)
    model = geoadapt.create_backbone("dust3r", pretrained=path, enc_num_heads=4, dec_num_heads=4)
    _same_predictions(model, source)
    _same_predictions(geoadapt.create_backbone("dust3r_tiny", pretrained=path), source)
    with pytest.raises(CheckpointError, match="does not fit preset 'dust3r_tiny_dpt'.*dec_depth"):
        geoadapt.create_backbone("dust3r_tiny_dpt", pretrained=path)


def test_missing_and_unexpected_keys_are_listed(tmp_path, source):
    state = dict(source[0].state_dict())
    del state["enc_blocks.1.attn.qkv.bias"]
    state["extra.weight"] = torch.zeros(1)
    path = _official_pth(tmp_path / "broken.pth", state)
    with pytest.raises(CheckpointError, match=r"1 missing: enc_blocks.1.attn.qkv.bias(.|\n)*1 unexpected: extra.weight"):
        geoadapt.create_backbone("dust3r", pretrained=path)


def test_arguments_must_agree_with_the_file(tmp_path, source):
    path = _official_pth(tmp_path / "tiny.pth", source[0].state_dict())
    with pytest.raises(CheckpointError, match="dec_depth: file 2 vs argument 3"):
        geoadapt.create_backbone("dust3r", pretrained=path, dec_depth=3)
    frozen = geoadapt.create_backbone("dust3r", pretrained=path, freeze="encoder")
    assert frozen.config["freeze"] == "encoder"
    assert not frozen.enc_blocks[0].attn.qkv.weight.requires_grad and frozen.dec_blocks[0].attn.qkv.weight.requires_grad
    assert not any(p.is_meta for p in frozen.parameters())


def test_croco_checkpoint_without_second_decoder_starts_it_as_a_copy(tmp_path, source):
    state = {k: v for k, v in source[0].state_dict().items() if not k.startswith("dec_blocks2.")}
    model = geoadapt.create_backbone("dust3r", pretrained=_official_pth(tmp_path / "croco.pth", state))
    for key, value in model.dec_blocks.state_dict().items():
        assert torch.equal(model.dec_blocks2.state_dict()[key], value)


def test_dpt_alias_names_are_interchangeable():
    model = geoadapt.create_backbone("dust3r_tiny_dpt")
    official = model.state_dict()
    without_aliases = {k: v for k, v in official.items() if ".scratch.layer_rn." not in k}
    only_aliases = {k: v for k, v in official.items() if not (".scratch.layer" in k and "_rn.weight" in k
                                                             and ".layer_rn." not in k)}
    assert len(official) - len(without_aliases) == 8 and len(official) - len(only_aliases) == 8
    for state in (official, without_aliases, only_aliases):
        model.load_state_dict(state, strict=True)
        assert set(complete_state_dict(state, model.dust3r_config)) == set(official)


LIGHT_DPT = dict(enc_embed_dim=96, enc_depth=2, enc_num_heads=4, dec_embed_dim=64, dec_depth=4, dec_num_heads=4,
                 head_type="dpt", dpt_layer_dims=(8, 16, 24, 32), dpt_feature_dim=16)


def test_a_light_dpt_loads_from_its_own_checkpoint_and_from_bare_weights(tmp_path):
    """Other DPT widths (a small model's head): its constructor string names them, a bare state dict shows them."""
    torch.manual_seed(0)
    model = geoadapt.create_backbone("dust3r", **LIGHT_DPT)
    official = geoadapt.create_backbone("dust3r", **{**LIGHT_DPT, "dec_depth": 10, "dpt_layer_dims": (96, 192, 384, 768),
                                                     "dpt_feature_dim": 256})
    assert sum(p.numel() for p in model.downstream_head1.parameters()) < 0.05 * sum(
        p.numel() for p in official.downstream_head1.parameters())
    images = torch.rand(1, 2, 3, 32, 48)
    with torch.no_grad():
        expected = model(images).points
    assert expected.shape == (1, 2, 32, 48, 3)
    string = model.dust3r_config.constructor_string()
    assert "dpt_layer_dims=(8, 16, 24, 32)" in string and "dpt_feature_dim=16" in string
    assert "dpt_" not in official.dust3r_config.constructor_string()  # what the official constructor accepts
    bare = tmp_path / "light.safetensors"
    save_model(model, str(bare))  # one name per shared tensor, as safetensors requires
    for path in (_official_pth(tmp_path / "light.pth", model.state_dict(), string), bare):
        loaded = geoadapt.create_backbone("dust3r", pretrained=path, enc_num_heads=4, dec_num_heads=4)
        assert loaded.dust3r_config.dpt_layer_dims == (8, 16, 24, 32) and loaded.dust3r_config.dpt_feature_dim == 16
        with torch.no_grad():
            assert torch.equal(loaded(images).points, expected)
