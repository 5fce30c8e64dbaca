"""attach_lora: peft LoRA that keeps the checkpoint's weights and outputs, trains only adapters, targets presets."""

import re

import pytest
import torch
from torch import nn

import geoadapt
from geoadapt.plugins.lora import LoraAdapterConfig, resolve_lora_targets

ATTENTION = {"attn.qkv", "attn.proj", "cross_attn.projq", "cross_attn.projk", "cross_attn.projv", "cross_attn.proj"}


def _module_names(model, kind=nn.Linear):
    return {name for name, module in model.named_modules() if type(module) is kind}


def test_attach_keeps_every_base_weight_and_output(toy_backbone, images):
    checkpoint = {key: value.clone() for key, value in toy_backbone.state_dict().items()}
    expected = toy_backbone(images)
    model = geoadapt.attach_lora(toy_backbone)
    assert model is toy_backbone
    state = model.state_dict()
    for key, value in checkpoint.items():
        module, _, leaf = key.rpartition(".")
        wrapped = f"{module}.base_layer.{leaf}"
        assert torch.equal(state[wrapped] if module in model.lora_targets else state[key], value), key
    for mode in (model.eval, model.train):  # LoRA B starts at zero, so even the dropout branch adds nothing
        mode()
        out = model(images)
        assert torch.equal(out.points, expected.points) and torch.equal(out.conf, expected.conf)


def test_only_lora_parameters_require_grad(toy_backbone):
    model = geoadapt.attach_lora(toy_backbone, rank=4)
    trainable = {name: p for name, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(re.search(r"\.lora_[AB]\.", name) for name in trainable)
    expected = sum(4 * (module.in_features + module.out_features) for name, module in model.named_modules()
                   if name in model.lora_targets for module in [module.get_base_layer()])
    assert sum(p.numel() for p in trainable.values()) == expected


def test_colonadapter_preset_is_attention_of_encoder_and_both_decoders(toy_backbone):
    linears = _module_names(toy_backbone)
    model = geoadapt.attach_lora(toy_backbone)
    expected = {name for name in linears
                if name.split(".")[0] in ("enc_blocks", "dec_blocks", "dec_blocks2") and name.split(".", 2)[2] in ATTENTION}
    assert set(model.lora_targets) == expected
    assert any(name.startswith("dec_blocks2.") and name.endswith("cross_attn.projk") for name in expected)
    assert not any("mlp" in name or "head" in name or name == "decoder_embed" for name in model.lora_targets)
    assert model.adapter_configs["lora"]["targeted"] == list(model.lora_targets)


def test_attention_mlp_preset_adds_the_mlps(toy_backbone):
    colonadapter = set(resolve_lora_targets(toy_backbone, "colonadapter"))
    both = set(resolve_lora_targets(toy_backbone, "attention+mlp"))
    assert both - colonadapter == {name for name in _module_names(toy_backbone) if ".mlp.fc" in name}


def test_layers_selects_the_first_blocks_of_every_stack(toy_backbone):
    names = resolve_lora_targets(toy_backbone, "colonadapter", layers=2)
    assert {int(name.split(".")[1]) for name in names} == {0, 1}
    assert {name.split(".")[0] for name in names} == {"enc_blocks", "dec_blocks", "dec_blocks2"}
    assert {int(name.split(".")[1]) for name in resolve_lora_targets(toy_backbone, layers=[1, 4])} == {1, 4}


def test_explicit_list_and_regex_targets(toy_backbone):
    assert resolve_lora_targets(toy_backbone, ["decoder_embed"]) == ["decoder_embed"]
    assert set(resolve_lora_targets(toy_backbone, ["mlp.fc1"])) == {n for n in _module_names(toy_backbone)
                                                                      if n.endswith("mlp.fc1")}
    assert resolve_lora_targets(toy_backbone, r"dec_blocks2\.5\.attn\.qkv") == ["dec_blocks2.5.attn.qkv"]


def test_training_moves_the_outputs(toy_backbone, images):
    expected = toy_backbone(images).points.detach()
    model = geoadapt.attach_lora(toy_backbone, dropout=0.0)
    optimizer = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=1.0)
    model(images).points.square().mean().backward()
    optimizer.step()
    assert not torch.allclose(model(images).points, expected)


def test_config_object_equals_keyword_arguments(toy_backbone):
    model = geoadapt.attach_lora(toy_backbone, config=LoraAdapterConfig(rank=8, targets="attention+mlp"))
    assert model.adapter_configs["lora"]["rank"] == 8 and any("mlp" in n for n in model.lora_targets)


@pytest.mark.parametrize("arguments, message", [
    ({"targets": "no_such_module"}, "match no module"),
    ({"targets": ["nothing.here"]}, "match no module"),
    ({"targets": "enc_blocks.(("}, "nor a valid regex"),
    ({"layers": 0}, r"1\.\.6"),
    ({"layers": 7}, r"1\.\.6"),
    ({"layers": [6]}, r"0\.\.5"),
    ({"rank": 0}, "rank"),
    ({"dropout": 1.0}, "dropout"),
])
def test_bad_arguments_name_what_is_expected(toy_backbone, arguments, message):
    with pytest.raises(ValueError, match=message):
        geoadapt.attach_lora(toy_backbone, **arguments)


def test_attaching_twice_or_mixing_config_and_arguments_errors(toy_backbone):
    with pytest.raises(ValueError, match="not both"):
        geoadapt.attach_lora(toy_backbone, rank=4, config=LoraAdapterConfig())
    geoadapt.attach_lora(toy_backbone)
    with pytest.raises(ValueError, match="attached to this ToyPairBackbone already"):
        geoadapt.attach_lora(toy_backbone)


def test_a_plain_module_is_refused():
    with pytest.raises(TypeError, match="GeometryBackbone"):
        geoadapt.attach_lora(nn.Linear(2, 2))
