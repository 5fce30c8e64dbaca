"""save_adapters / load_adapters / merge_adapters, and attach order independence."""

import json

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn

import geoadapt
from geoadapt.plugins.adapter_io import adapter_state_dict, base_state_dict
from geoadapt.plugins.lora import lora_targets
from geoadapt.weights import CheckpointError


def _fresh_copy(model):
    """A new base model with ``model``'s base weights (as create_backbone(..., pretrained=...) would give)."""
    copy = geoadapt.create_backbone(model.preset)
    copy.load_state_dict(model.state_dict())
    return copy


def _records(model):
    """The adapter records an adapter file would hold for ``model``."""
    return {name: attached.record() for name, attached in geoadapt.model_state(model).adapters.items()}


def _train_a_few_steps(model, images, steps=3):
    model.train()
    optimizer = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.1)
    for _ in range(steps):
        optimizer.zero_grad()
        model(images).points.square().mean().backward()
        optimizer.step()
    return model.eval()


@pytest.fixture
def trained(dust3r_tiny, images):
    base = _fresh_copy(dust3r_tiny)
    geoadapt.attach_drm(geoadapt.attach_lora(dust3r_tiny, rank=4), layers=2)
    return base, _train_a_few_steps(dust3r_tiny, images)


def test_round_trip_gives_identical_outputs(trained, images, tmp_path):
    base, model = trained
    path = geoadapt.save_adapters(model, tmp_path / "adapters.safetensors")
    with safe_open(str(path), framework="pt") as handle:
        keys, record = set(handle.keys()), json.loads(handle.metadata()["geoadapt"])
    assert keys == set(adapter_state_dict(model)) and not keys & set(base.state_dict())
    assert record["backbone"] == {"family": "dust3r", "preset": "dust3r_tiny", "config": base.config}
    assert [entry["kind"] for entry in record["adapters"]] == ["lora", "drm"]
    restored = geoadapt.load_adapters(_fresh_copy(base), path)
    expected, out = model(images), restored(images)
    assert torch.equal(out.points, expected.points) and torch.equal(out.conf, expected.conf)
    assert _records(restored) == _records(model)
    assert {n for n, p in restored.named_parameters() if p.requires_grad} == \
        {n for n, p in model.named_parameters() if p.requires_grad}


def test_adapters_take_the_mode_of_the_model(dust3r_tiny):
    geoadapt.attach_drm(geoadapt.attach_lora(dust3r_tiny), layers=2)
    assert [name for name, module in dust3r_tiny.named_modules() if module.training] == []
    dust3r_tiny.train()
    assert dust3r_tiny.drm.encoder.bn1.training and dust3r_tiny.enc_blocks[0].attn.qkv.lora_dropout.training


def test_attach_order_does_not_matter(dust3r_tiny, images):
    lora_first = geoadapt.attach_drm(geoadapt.attach_lora(_fresh_copy(dust3r_tiny)), layers=2)
    drm_first = geoadapt.attach_lora(geoadapt.attach_drm(_fresh_copy(dust3r_tiny), layers=2))
    _train_a_few_steps(lora_first, images)
    state = adapter_state_dict(lora_first)
    assert set(state) == set(adapter_state_dict(drm_first))
    assert {n for n, p in lora_first.named_parameters() if p.requires_grad} == \
        {n for n, p in drm_first.named_parameters() if p.requires_grad}
    own = drm_first.state_dict(keep_vars=True)
    with torch.no_grad():
        for key, value in state.items():
            own[key].copy_(value)
    torch.testing.assert_close(drm_first(images).points, lora_first(images).points, atol=1e-6, rtol=0)


def test_merge_gives_plain_linears_and_the_same_outputs(trained, images, tmp_path):
    base, model = trained
    expected = model(images)
    merged = geoadapt.merge_adapters(model)
    assert merged is model
    assert all(type(model.get_submodule(name)) is nn.Linear for name in lora_targets(model))
    assert set(model.state_dict()) == set(base.state_dict()) | {k for k in model.state_dict() if k.startswith("drm.")}
    state = geoadapt.model_state(model)
    assert hasattr(model, "drm") and list(state.adapters) == ["drm"] and list(state.merged) == ["lora"]
    torch.testing.assert_close(model(images).points, expected.points, atol=1e-5, rtol=1e-5)
    changed = [name for name in lora_targets(model)
               if not torch.equal(model.get_submodule(name).weight, base.get_submodule(name).weight)]
    assert changed, "training moved LoRA, so merging must change the base weights"
    with pytest.raises(ValueError, match="merged into the base weights"):
        geoadapt.save_adapters(model, tmp_path / "merged.safetensors")


def test_mismatched_adapter_files_are_refused(trained, tmp_path):
    base, model = trained
    path = geoadapt.save_adapters(model, tmp_path / "adapters.safetensors")
    with pytest.raises(CheckpointError, match="'dust3r_tiny'.*but the model is 'dust3r_tiny_dpt'"):
        geoadapt.load_adapters(geoadapt.create_backbone("dust3r_tiny_dpt"), path)
    deeper = geoadapt.create_backbone("dust3r_tiny", dec_depth=3)
    with pytest.raises(CheckpointError, match="dec_depth: file 2 vs model 3"):
        geoadapt.load_adapters(deeper, path)
    with pytest.raises(ValueError, match="fresh base model"):
        geoadapt.load_adapters(model, path)
    save_file({"x": torch.zeros(1)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(CheckpointError, match="not a geoadapt adapter file"):
        geoadapt.load_adapters(_fresh_copy(base), tmp_path / "plain.safetensors")
    with pytest.raises(CheckpointError, match="does not exist"):
        geoadapt.load_adapters(_fresh_copy(base), tmp_path / "missing.safetensors")


def test_a_file_with_missing_tensors_lists_them(trained, tmp_path):
    base, model = trained
    path = geoadapt.save_adapters(model, tmp_path / "adapters.safetensors")
    with safe_open(str(path), framework="pt") as handle:
        metadata = handle.metadata()
        tensors = {key: handle.get_tensor(key) for key in handle.keys() if not key.startswith("drm.fusions.0.")}
    save_file(tensors, str(tmp_path / "cut.safetensors"), metadata=metadata)
    with pytest.raises(CheckpointError, match="2 missing: drm.fusions.0.out"):
        geoadapt.load_adapters(_fresh_copy(base), tmp_path / "cut.safetensors")


def test_saving_without_adapters_errors(dust3r_tiny, tmp_path):
    with pytest.raises(ValueError, match="no adapter is attached"):
        geoadapt.save_adapters(dust3r_tiny, tmp_path / "none.safetensors")


def test_the_shipped_recipe_attaches_through_the_registry():
    from geoadapt.adapters import adapter_spec

    model = geoadapt.create_backbone("dust3r_tiny_dpt")
    for adapter in geoadapt.load_recipe("colonadapter").adapters:
        assert adapter_spec(adapter.name).attach(model, **adapter.options) is model
    state = geoadapt.model_state(model)
    assert list(state.adapters) == ["lora", "drm"]
    assert len(model.drm.fusions) == 6 and state.adapters["lora"].config.rank == 16


def test_lora_saved_for_peft_is_read_back_by_peft_itself(tmp_path):
    from peft import PeftModel

    model = geoadapt.attach_lora(geoadapt.create_backbone("dust3r_tiny"), rank=4, dropout=0.0)
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if "lora_B" in name:
                parameter.normal_(0, 0.05)
    model.eval()
    geoadapt.save_adapters(model, tmp_path / "adapters.safetensors", peft_folder=tmp_path / "peft")
    assert {p.name for p in (tmp_path / "peft").iterdir()} == {"adapter_config.json", "adapter_model.safetensors"}
    def base():
        fresh = geoadapt.create_backbone("dust3r_tiny")
        fresh.load_state_dict(base_state_dict(model))
        return fresh

    restored = PeftModel.from_pretrained(base(), str(tmp_path / "peft")).eval()
    images = torch.rand(1, 2, 3, 32, 32)
    with torch.no_grad():
        expected, got = model(images).points, restored(images).points
        assert not torch.allclose(expected, base()(images).points)
    torch.testing.assert_close(got, expected)
