"""Presets: every key and shape of the official checkpoints, parameter counts, registration."""

import json

import pytest
import torch

import geoadapt
from geoadapt.backbones.dust3r import PRESETS

OFFICIAL = {"dust3r_vitl_224_linear": "DUSt3R_ViTLarge_BaseDecoder_224_linear",
            "dust3r_vitl_512_linear": "DUSt3R_ViTLarge_BaseDecoder_512_linear",
            "dust3r_vitl_512_dpt": "DUSt3R_ViTLarge_BaseDecoder_512_dpt"}


@pytest.mark.parametrize("preset", sorted(OFFICIAL))
def test_state_dict_equals_the_official_one(preset, reference_dir):
    reference = json.loads((reference_dir / "dust3r" / f"keys_{OFFICIAL[preset]}.json").read_text())
    with torch.device("meta"):  # shapes only: no 2 GB allocation
        model = geoadapt.create_backbone(preset)
    state = model.state_dict()
    assert [(k, list(v.shape)) for k, v in state.items()] == [(e["key"], e["shape"]) for e in reference["state_dict"]]
    assert all(v.dtype == torch.float32 for v in state.values())
    assert len(state) == reference["num_state_dict_entries"]
    assert sum(p.numel() for p in model.parameters()) == reference["total_parameter_elements"]
    assert list(model.buffers()) == []
    variables = model.state_dict(keep_vars=True)
    aliases = [e for e in reference["state_dict"] if e.get("alias_of")]
    assert len(aliases) == reference["num_alias_entries"]
    for entry in aliases:  # one tensor under two names, as in the official module
        assert variables[entry["key"]] is variables[entry["alias_of"]]
    for name, value in reference["effective_kwargs_with_defaults"].items():
        if name in ("img_size", "enc_embed_dim", "enc_depth", "dec_depth", "head_type", "patch_embed_cls"):
            assert model.config[name] == value, name


def test_tiny_presets_match_the_golden_architectures(reference_dir):
    for preset, case in (("dust3r_tiny", "golden_linear_tiny"), ("dust3r_tiny_dpt", "golden_dpt_tiny")):
        meta = json.loads((reference_dir / "dust3r" / f"{case}.meta.json").read_text())
        state = geoadapt.create_backbone(preset).state_dict()
        assert [(k, list(v.shape)) for k, v in state.items()] == [
            (e["key"], e["shape"]) for e in meta["state_dict_manifest"]]


def test_mini_preset_is_small_and_square_grid():
    model = geoadapt.create_backbone("dust3r_mini")
    assert sum(p.numel() for p in model.parameters()) < 7_000_000
    assert model.token_grid(*model.dust3r_config.img_size) == (8, 8)
    with torch.no_grad():
        out = model(torch.rand(1, 2, 3, 128, 128))
    assert out.points.shape == (1, 2, 128, 128, 3)


def test_every_preset_is_registered_and_listed():
    names = geoadapt.list_backbones("dust3r*")
    assert set(PRESETS) | {"dust3r"} == set(names)


def test_family_takes_official_keyword_arguments_with_official_defaults():
    model = geoadapt.create_backbone("dust3r", enc_embed_dim=96, enc_depth=1, enc_num_heads=4, dec_embed_dim=64,
                                     dec_depth=1, dec_num_heads=4, depth_mode=("exp", -float("inf"), float("inf")))
    assert model.preset == "dust3r" and model.config["mlp_ratio"] == 4 and model.config["patch_size"] == 16
    assert model.config["conf_mode"] == ["exp", 1, float("inf")] and model.config["head_type"] == "linear"
    with pytest.raises(ValueError, match="unknown AsymmetricCroCo3DStereo argument"):
        geoadapt.create_backbone("dust3r", enc_dim=3)
