"""VGGTConfig: the nested form round-trips, the tiny preset is the golden architecture, bad values name their key."""

import json

import pytest

import geoadapt
from geoadapt.backbones.vggt import VGGT_1B_CONFIG, VGGT_TINY_CONFIG, VGGTConfig
from geoadapt.backbones.vggt.config import AggregatorConfig, DPTHeadConfig


def test_the_tiny_preset_resolves_to_the_golden_files_config(reference_dir):
    meta = json.loads((reference_dir / "vggt" / "golden_vggt_tiny.meta.json").read_text())
    recorded = {key: value for key, value in meta["config"].items() if key not in ("seed", "input")}
    assert VGGTConfig.from_nested(VGGT_TINY_CONFIG).to_dict() == VGGTConfig.from_nested(recorded).to_dict()


def test_nested_form_round_trips_and_sections_are_typed():
    config = VGGTConfig.from_nested(VGGT_TINY_CONFIG)
    assert isinstance(config.aggregator, AggregatorConfig) and isinstance(config.point_head, DPTHeadConfig)
    assert config.aggregator.cached_layer_indices == (0, 2, 3, 4)
    assert VGGTConfig.from_nested(config.to_dict()) == config
    assert VGGTConfig().to_dict() == VGGT_1B_CONFIG and VGGT_1B_CONFIG["depth_head"]["activation"] == "exp"


def test_model_config_is_the_nested_form_of_its_typed_config():
    model = geoadapt.create_backbone("vggt_tiny")
    assert model.config == model.vggt_config.to_dict() and model.vggt_config.embed_dim == 64


def test_derived_widths_follow_embed_dim_unless_given():
    config = VGGTConfig.from_nested(embed_dim=32, patch_embed={"num_heads": 2}, aggregator={"num_heads": 2})
    assert config.patch_embed.embed_dim == 32
    assert config.camera_head.dim_in == config.point_head.dim_in == config.track_head.dim_in == 64
    with pytest.raises(ValueError, match=r"patch_embed\.embed_dim \(64\) must equal embed_dim \(32\)"):
        VGGTConfig.from_nested(VGGT_TINY_CONFIG, embed_dim=32)


@pytest.mark.parametrize("change, error, match", [
    ({"aggregator": {"depth": "5"}}, TypeError, r"config\.aggregator\.depth must be an int"),
    ({"point_head": {"out_channels": 8}}, TypeError, r"config\.point_head\.out_channels must be a list of ints"),
    ({"enable_track": 1}, TypeError, r"config\.enable_track must be a bool"),
    ({"camera_head": 3}, TypeError, r"config\.camera_head must be a dict"),
    ({"track_head": {"feature_extractor": {"featurez": 8}}}, ValueError,
     r"config\.track_head\.feature_extractor key 'featurez'"),
    ({"camera_head": {"fl_act": "tanh"}}, ValueError, r"camera_head\.fl_act"),
])
def test_wrong_types_and_unknown_keys_name_the_key(change, error, match):
    with pytest.raises(error, match=match):
        VGGTConfig.from_nested(VGGT_TINY_CONFIG, **change)
