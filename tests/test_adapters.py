"""The adapter records: an adapter registered here, and nowhere else, is attached by a recipe, saved, loaded back,
merged and exported by the generic code; one state object on the model records it."""

from dataclasses import dataclass

import pytest
import torch
from torch import nn

import geoadapt
from geoadapt.adapters import adapter_spec, base_state_dict, install_adapter, register_adapter
from geoadapt.backbone_base import FeatureInjector
from geoadapt.registry import ADAPTERS
from geoadapt.weights import CheckpointError


@dataclass
class TokenBiasConfig:
    """How many blocks get a bias."""

    layers: int = 1


class TokenBias(FeatureInjector):
    """A learned vector added to the tokens at the selected sites (zero at the start: outputs unchanged)."""

    def __init__(self, sites) -> None:
        super().__init__()
        self.bias = nn.ParameterDict({str(site.index): nn.Parameter(torch.zeros(site.dim)) for site in sites})

    def encode(self, images, grid):
        return None

    def inject(self, site, tokens, encoded, stream):
        key = str(site.index)
        return tokens + self.bias[key] if key in self.bias else tokens


def install_token_bias(model, config):
    sites = [site for site in model.injection_sites() if site.block is None or site.block < config.layers]
    model.add_injector("token_bias", TokenBias(sites))
    return {"sites": [site.name for site in sites]}


def attach_token_bias(model, layers: int = 1):
    return install_adapter(model, "token_bias", TokenBiasConfig(layers=layers))


@pytest.fixture
def token_bias(monkeypatch):
    """The toy adapter registered for one test only."""
    monkeypatch.setattr(ADAPTERS, "_entries", dict(ADAPTERS._entries))
    return register_adapter("token_bias", config_class=TokenBiasConfig, install=install_token_bias,
                            attach=attach_token_bias, key_prefix="token_bias")


def _trained(model):
    """``model`` with its token biases moved off zero, as training would."""
    with torch.no_grad():
        for index, bias in enumerate(model.token_bias.bias.values()):
            bias.fill_(0.25 * (index + 1))
    return model.eval()


def test_a_registered_adapter_is_saved_and_loaded_back_by_the_generic_code(token_bias, tmp_path):
    model = geoadapt.create_backbone("dust3r_tiny")
    images = torch.rand(1, 2, 3, 32, 32)
    before = model(images).points
    assert attach_token_bias(model, layers=1) is model
    assert torch.equal(model(images).points, before)  # identity at attach time
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    assert trainable == {name for name, _ in model.token_bias.named_parameters(prefix="token_bias")}
    _trained(model)
    path = geoadapt.save_adapters(model, tmp_path / "token_bias.safetensors")
    fresh = geoadapt.create_backbone("dust3r_tiny")
    fresh.load_state_dict(base_state_dict(model))  # the same base weights, no adapter
    restored = geoadapt.load_adapters(fresh, path)
    state = geoadapt.model_state(restored)
    assert list(state.adapters) == ["token_bias"] and state.adapters["token_bias"].config == TokenBiasConfig(1)
    assert state.adapters["token_bias"].placement == {"sites": ["decoder_embed", "dec_blocks.0"]}
    with torch.no_grad():
        assert torch.equal(restored(images).points, model(images).points)


def test_a_registered_adapter_goes_through_a_recipe_and_stays_through_merge_and_export(token_bias, tmp_path):
    from geoadapt.export import export_model, load_exported
    from geoadapt.recipe import build_model

    recipe = geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused", "adapters=[{token_bias: {layers: 2}}]"])
    model = _trained(build_model(recipe))
    assert list(geoadapt.model_state(model).adapters) == ["token_bias"]
    geoadapt.merge_adapters(model)  # no merge hook: it stays attached
    assert list(geoadapt.model_state(model).adapters) == ["token_bias"] and not geoadapt.model_state(model).merged
    with pytest.warns(UserWarning, match="cannot hold the TokenBias"):
        written = export_model(model, tmp_path / "model.pth", format="dust3r-pth")
    images = torch.rand(1, 2, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(load_exported(written)(images).points, model(images).points)


def test_a_file_naming_an_adapter_geoadapt_does_not_know_is_refused(token_bias, tmp_path):
    model = _trained(attach_token_bias(geoadapt.create_backbone("dust3r_tiny")))
    path = geoadapt.save_adapters(model, tmp_path / "token_bias.safetensors")
    ADAPTERS._entries.pop("token_bias")
    with pytest.raises(CheckpointError, match="unknown adapter 'token_bias'"):
        geoadapt.load_adapters(geoadapt.create_backbone("dust3r_tiny"), path)


def test_an_adapter_registered_without_a_record_is_named_with_the_fix(monkeypatch):
    monkeypatch.setattr(ADAPTERS, "_entries", dict(ADAPTERS._entries))
    ADAPTERS.add("bare", lambda model: model)
    with pytest.raises(TypeError, match="register adapters with geoadapt.adapters.register_adapter"):
        adapter_spec("bare")


def test_attaching_the_same_adapter_twice_is_refused(token_bias):
    model = attach_token_bias(geoadapt.create_backbone("dust3r_tiny"))
    with pytest.raises(ValueError, match="'token_bias' adapter is attached to this Dust3rBackbone already"):
        attach_token_bias(model)
