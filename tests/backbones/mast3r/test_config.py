"""MASt3R's constructor arguments: the released string parses without eval, descriptor options are checked."""

import json

import pytest

from geoadapt.backbones.dust3r import ConfigError, parse_constructor_string
from geoadapt.backbones.mast3r import Mast3rConfig
from geoadapt.backbones.mast3r.presets import PRESETS

from .golden import KEYS


def test_the_released_strings_parse_to_the_preset():
    keys = json.loads(KEYS.read_text())
    for field in ("model_string_in_checkpoint_args", "model_string_used_by_official_load_model"):
        config = Mast3rConfig.from_kwargs(parse_constructor_string(keys[field], field, Mast3rConfig))
        assert config.architecture() == PRESETS["mast3r_vitl_512_catmlpdpt_metric"].architecture()
        assert (config.desc_dim, config.two_confs, config.effective_desc_conf_mode) == (24, True, ("exp", 0, float("inf")))


def test_desc_conf_mode_defaults_to_conf_mode():
    config = Mast3rConfig(dec_depth=10)
    assert config.desc_conf_mode is None and config.effective_desc_conf_mode == config.conf_mode


@pytest.mark.parametrize("kwargs, match", [
    ({"head_type": "dpt"}, "head_type must be 'catmlp\\+dpt'"),
    ({"output_mode": "pts3d"}, "output_mode must be 'pts3d\\+desc<N>'"),
    ({"desc_mode": "raw"}, "desc_mode must contain 'norm'"),
    ({"desc_conf_mode": ("tanh", 0, 1)}, "desc_conf_mode must be"),
    ({"dec_depth": 8}, "needs dec_depth >= 10"),
    ({"two_confs": 1}, "two_confs must be True or False"),
])
def test_bad_head_arguments_are_refused_naming_them(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Mast3rConfig.from_kwargs({"dec_depth": 10, **kwargs})


def test_a_dust3r_string_is_not_a_mast3r_one():
    with pytest.raises(ConfigError, match="only AsymmetricMASt3R"):
        parse_constructor_string("AsymmetricCroCo3DStereo(enc_depth=2)", "args.model", Mast3rConfig)
    with pytest.raises(ConfigError, match="unknown AsymmetricMASt3R argument 'descriptors'"):
        parse_constructor_string("AsymmetricMASt3R(descriptors=24)", "args.model", Mast3rConfig)
