"""The adapter contract, for every adapter in ADAPTERS: the identity at init, only its own parameters train, and its
weights save and load back onto a fresh model."""

import pytest
import torch

import geoadapt
from geoadapt.plugins.adapter_io import adapter_state_dict, base_state_dict
from geoadapt.registry import ADAPTERS

SMALL_OPTIONS = {"lora": {"rank": 4}, "drm": {"layers": 1, "encoder": "test_resnet"}}
"""Cheap options per adapter; an adapter not named here is attached with its defaults."""


def _attach(model, name):
    return ADAPTERS.get(name).attach(model, **SMALL_OPTIONS.get(name, {}))


@pytest.fixture(scope="module")
def base():
    torch.manual_seed(0)
    return geoadapt.create_backbone("dust3r_tiny")


@pytest.fixture
def images():
    return torch.rand(1, 2, 3, 32, 48)


def _fresh(base):
    model = geoadapt.create_backbone(base.preset)
    model.load_state_dict(base.state_dict())
    return model


@pytest.fixture(params=ADAPTERS.names())
def adapted(request, base):
    """``(name, base model, the same weights with the adapter attached)``."""
    return request.param, base, _attach(_fresh(base), request.param)


def test_attach_works_in_place_and_is_the_identity(adapted, images, assert_same_outputs):
    name, base, model = adapted
    fresh = _fresh(base)
    assert _attach(fresh, name) is fresh
    with torch.no_grad():
        assert_same_outputs(model(images), base(images), atol=1e-6)


def test_only_its_own_parameters_train(adapted, images):
    _, base, model = adapted
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    assert trainable and trainable <= set(adapter_state_dict(model))
    assert set(base_state_dict(model)) == set(base.state_dict()), "the base weights keep their checkpoint names"
    model.train()
    model(images).points.square().mean().backward()
    touched = {n for n, p in model.named_parameters() if p.grad is not None}
    assert touched and touched <= trainable


def test_saves_and_loads_back(adapted, images, tmp_path, assert_same_outputs):
    _, base, model = adapted
    with torch.no_grad():
        for parameter in model.parameters():
            if parameter.requires_grad:
                parameter.add_(0.05 * torch.randn_like(parameter))
        changed = model(images)
    assert not torch.equal(changed.points, base(images).points), "the perturbed adapter changes the outputs"
    path = geoadapt.save_adapters(model, tmp_path / "adapters.safetensors")
    restored = geoadapt.load_adapters(_fresh(base), path)
    with torch.no_grad():
        assert_same_outputs(restored(images), changed)
    assert {name: attached.config for name, attached in geoadapt.model_state(restored).adapters.items()} == \
        {name: attached.config for name, attached in geoadapt.model_state(model).adapters.items()}
