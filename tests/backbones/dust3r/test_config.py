"""Dust3rConfig and the literal parser of official constructor strings."""

import json

import pytest

from geoadapt.backbones.dust3r.config import ConfigError, Dust3rConfig, parse_constructor_string

INF = float("inf")


def test_parses_every_official_string(reference_dir):
    for name in ("224_linear", "512_linear", "512_dpt"):
        reference = json.loads((reference_dir / "dust3r" /
                                f"keys_DUSt3R_ViTLarge_BaseDecoder_{name}.json").read_text())
        for key in ("model_string_in_checkpoint_args", "model_string_used_by_official_load_model"):
            kwargs = parse_constructor_string(reference[key])
            config = Dust3rConfig.from_kwargs(kwargs)
            assert config.depth_mode == ("exp", -INF, INF) and config.conf_mode == ("exp", 1, INF)
            assert config.enc_embed_dim == 1024 and config.dec_depth == 12
            assert config.head_type == reference["effective_kwargs_with_defaults"]["head_type"]
            assert config.img_size == tuple(reference["effective_kwargs_with_defaults"]["img_size"])


def test_values_are_literals():
    kwargs = parse_constructor_string("AsymmetricCroCo3DStereo(img_size=(512, 384), depth_mode=('exp', -inf, inf),"
                                      " mlp_ratio=4.0, landscape_only=False, enc_depth=+2)")
    assert kwargs == {"img_size": (512, 384), "depth_mode": ("exp", -INF, INF), "mlp_ratio": 4.0,
                      "landscape_only": False, "enc_depth": 2}


@pytest.mark.parametrize("text, words", [
    ("AsymmetricCroCo3DStereo(enc_depth=__import__('os').system('true'))", "not a literal"),
    ("AsymmetricCroCo3DStereo(enc_depth=2 + 2)", "not a literal"),
    ("AsymmetricCroCo3DStereo(enc_depth=depth)", "not a literal"),
    ("AsymmetricCroCo3DStereo(norm_layer=partial(nn.LayerNorm, eps=1e-6))", "unknown"),
    ("AsymmetricCroCo3DStereo(bogus=1)", "unknown AsymmetricCroCo3DStereo argument 'bogus'"),
    ("AsymmetricCroCo3DStereo(12)", "positional"),
    ("AsymmetricCroCo3DStereo(**kw)", "expansion"),
    ("AsymmetricMASt3R(enc_depth=2)", "only AsymmetricCroCo3DStereo"),
    ("os.system('x')", "must be a call"),
    ("AsymmetricCroCo3DStereo(enc_depth=2", "not a constructor call"),
    ("AsymmetricCroCo3DStereo(enc_depth=1, enc_depth=2)", "given twice"),
])
def test_refuses_anything_else(text, words):
    with pytest.raises(ConfigError, match=words.replace("(", r"\(")):
        parse_constructor_string(text)


@pytest.mark.parametrize("kwargs, words", [
    (dict(enc_embed_dim=100, enc_num_heads=3), "divisible by enc_num_heads"),
    (dict(dec_embed_dim=72, dec_num_heads=12), "divisible by 4"),
    (dict(pos_embed="cosine"), "cosine"),
    (dict(head_type="dpt", dec_depth=9), "dec_depth >= 10"),
    (dict(head_type="dpt", dec_depth=3, dpt_feature_dim=32), "dec_depth >= 4"),
    (dict(dpt_layer_dims=(8, 16, 24)), "dpt_layer_dims must be four positive ints"),
    (dict(dpt_feature_dim=15), "dpt_feature_dim must be a positive even int"),
    (dict(head_type="conv"), "head_type"),
    (dict(output_mode="pts3d+desc24"), "output_mode"),
    (dict(depth_mode=("exp", 0, INF)), "bounds must be"),
    (dict(conf_mode=("tanh", 1, INF)), "conf_mode"),
    (dict(enc_depth=0), "positive int"),
])
def test_config_checks(kwargs, words):
    with pytest.raises(ConfigError, match=words):
        Dust3rConfig(**kwargs)


def test_json_style_values_are_normalised():
    config = Dust3rConfig.from_kwargs({"img_size": [512, 512], "depth_mode": ["exp", "-inf", "Infinity"],
                                       "conf_mode": ["exp", 1, INF]})
    assert config.img_size == (512, 512) and config.depth_mode == ("exp", -INF, INF)
    assert Dust3rConfig.from_kwargs(config.to_dict()) == config


def test_a_light_dpt_needs_only_distinct_hooks():
    config = Dust3rConfig(head_type="dpt", dec_depth=4, dpt_layer_dims=[8, 16, 24, 32], dpt_feature_dim=16)
    assert config.dpt_layer_dims == (8, 16, 24, 32) and not config.official_dpt_widths
    assert Dust3rConfig.from_kwargs(parse_constructor_string(config.constructor_string())) == config
