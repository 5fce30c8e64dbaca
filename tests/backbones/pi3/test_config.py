"""The π³ architecture description: defaults, partial merges, the official constructor arguments, refusals."""

import pytest

from geoadapt.backbones.pi3.config import PI3_CONFIG, from_constructor_kwargs, resolve_config

from .golden import load_case


def test_defaults_are_the_official_model():
    config = resolve_config()
    assert config == PI3_CONFIG
    assert (config["encoder"]["embed_dim"], config["decoder"]["depth"], config["camera_decoder"]["out_dim"]) == (
        1024, 36, 512)


def test_the_golden_config_resolves_as_recorded():
    meta, _, _ = load_case()
    config = resolve_config(meta["config"])
    for part in ("encoder", "decoder", "point_decoder", "camera_decoder"):
        assert config[part] == {**PI3_CONFIG[part], **meta["config"][part]}


def test_official_constructor_arguments_translate():
    assert from_constructor_kwargs({}) == {"rope_freq": 100.0}
    assert from_constructor_kwargs({"pos_type": "rope10", "decoder_size": "large"}) == {"rope_freq": 10.0}


@pytest.mark.parametrize("kwargs, match", [
    ({"pos_type": "cosine"}, "pos_type must be 'rope<frequency>'"),
    ({"decoder_size": "base"}, "decoder_size='base' cannot run"),
    ({"decoder_size": "huge"}, "decoder_size must be one of"),
    ({"depth": 3}, "unknown Pi3 constructor argument"),
])
def test_bad_constructor_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        from_constructor_kwargs(kwargs, "config.json")


@pytest.mark.parametrize("config, match", [
    ({"decoder": {"embed_dim": 512}}, r"decoder.embed_dim \(512\) must equal encoder.embed_dim \(1024\)"),
    ({"encoder": {"heads": 4}}, "unknown π³ config.encoder key 'heads'"),
    ({"point_decoder": {"num_heads": 5}}, "point_decoder.dec_embed_dim 1024 is not divisible"),
    ({"camera_decoder": {"dec_embed_dim": 48, "num_heads": 8}}, "head dimension divisible by 4"),
    ({"decoder": {"depth": 1}}, "decoder.depth must be >= 2"),
    ({"encoder": {"block_chunks": 4}}, "block_chunks must be 0"),
])
def test_inconsistent_descriptions_are_refused_naming_the_key(config, match):
    with pytest.raises(ValueError, match=match):
        resolve_config(config)


def test_a_part_given_as_a_number_is_a_type_error():
    with pytest.raises(TypeError, match="config.encoder must be a dict"):
        resolve_config({"encoder": 3})
