"""attach_lora: peft LoRA that keeps the checkpoint's weights and outputs, trains only adapters, targets presets."""

import re

import pytest
import torch
from safetensors.torch import load_file, save_file
from torch import nn

import geoadapt
from geoadapt.plugins.lora import LoraAdapterConfig, lora_targets, resolve_lora_targets

ATTENTION = {"attn.qkv", "attn.proj", "cross_attn.projq", "cross_attn.projk", "cross_attn.projv", "cross_attn.proj"}


def _module_names(model, kind=nn.Linear):
    return {name for name, module in model.named_modules() if type(module) is kind}


def test_attach_keeps_every_base_weight_of_the_checkpoint_and_the_outputs(dust3r_tiny, images, tmp_path):
    save_file({key: value.contiguous() for key, value in dust3r_tiny.state_dict().items()}, tmp_path / "ckpt.safetensors")
    checkpoint = load_file(tmp_path / "ckpt.safetensors")
    pretrained = geoadapt.create_backbone("dust3r_tiny", pretrained=tmp_path / "ckpt.safetensors")
    expected = pretrained(images)
    model = geoadapt.attach_lora(pretrained)
    assert model is pretrained
    state = model.state_dict()
    for key, value in checkpoint.items():
        module, _, leaf = key.rpartition(".")
        wrapped = f"{module}.base_layer.{leaf}"
        assert torch.equal(state[wrapped] if module in lora_targets(model) else state[key], value), key
    assert len(state) == len(checkpoint) + 2 * len(lora_targets(model))  # plus lora_A, lora_B per target
    for mode in (model.eval, model.train):  # LoRA B starts at zero, so even the dropout branch adds nothing
        mode()
        out = model(images)
        assert torch.equal(out.points, expected.points) and torch.equal(out.conf, expected.conf)


def test_vggt_preset_is_attention_of_the_vit_and_both_aggregator_stacks():
    model = geoadapt.attach_lora(geoadapt.create_backbone("vggt_tiny"))
    parts = [re.fullmatch(r"(.+)\.\d+\.(.+)", name).groups() for name in lora_targets(model)]
    assert {stack for stack, _ in parts} == {"aggregator.patch_embed.blocks", "aggregator.frame_blocks",
                                             "aggregator.global_blocks"}
    assert {inner for _, inner in parts} == {"attn.qkv", "attn.proj"}


def test_pi3_preset_is_attention_of_encoder_and_decoder_not_the_branches():
    model = geoadapt.attach_lora(geoadapt.create_backbone("pi3_tiny"), targets="attention")
    parts = [re.fullmatch(r"(.+)\.\d+\.(.+)", name).groups() for name in lora_targets(model)]
    assert {stack for stack, _ in parts} == {"encoder.blocks", "decoder"}
    assert {inner for _, inner in parts} == {"attn.qkv", "attn.proj"}
    assert len(lora_targets(model)) == 2 * (2 + 4)  # 2 encoder and 4 decoder blocks


def test_mast3r_takes_the_dust3r_targets():
    model = geoadapt.attach_lora(geoadapt.create_backbone("mast3r_tiny"), targets="colonadapter")
    dust3r = geoadapt.attach_lora(geoadapt.create_backbone("dust3r_tiny_dpt"), targets="colonadapter")
    assert sorted(lora_targets(model)) == sorted(lora_targets(dust3r))


def test_only_lora_parameters_require_grad(dust3r_tiny):
    model = geoadapt.attach_lora(dust3r_tiny, rank=4)
    trainable = {name: p for name, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(re.search(r"\.lora_[AB]\.", name) for name in trainable)
    expected = sum(4 * (module.in_features + module.out_features) for name, module in model.named_modules()
                   if name in lora_targets(model) for module in [module.get_base_layer()])
    assert sum(p.numel() for p in trainable.values()) == expected


def test_colonadapter_preset_is_attention_of_encoder_and_both_decoders(dust3r_tiny):
    linears = _module_names(dust3r_tiny)
    model = geoadapt.attach_lora(dust3r_tiny)
    stacks = ("enc_blocks", "dec_blocks", "dec_blocks2")
    expected = {name for name in linears if name.split(".")[0] in stacks and name.split(".", 2)[2] in ATTENTION}
    assert set(lora_targets(model)) == expected
    assert any(name.startswith("dec_blocks2.") and name.endswith("cross_attn.projk") for name in expected)
    assert not any("mlp" in name or "head" in name or name == "decoder_embed" for name in lora_targets(model))
    assert geoadapt.model_state(model).adapters["lora"].placement["targeted"] == list(lora_targets(model))


def test_attention_mlp_preset_adds_the_mlps(dust3r_tiny):
    colonadapter = set(resolve_lora_targets(dust3r_tiny, "colonadapter"))
    both = set(resolve_lora_targets(dust3r_tiny, "attention+mlp"))
    assert both - colonadapter == {name for name in _module_names(dust3r_tiny) if ".mlp.fc" in name}


def test_layers_selects_the_first_blocks_of_every_stack(dust3r_tiny):
    names = resolve_lora_targets(dust3r_tiny, "colonadapter", layers=1)
    assert {int(name.split(".")[1]) for name in names} == {0}
    assert {name.split(".")[0] for name in names} == {"enc_blocks", "dec_blocks", "dec_blocks2"}
    assert {int(name.split(".")[1]) for name in resolve_lora_targets(dust3r_tiny, layers=[1])} == {1}


def test_explicit_list_and_regex_targets(dust3r_tiny):
    assert resolve_lora_targets(dust3r_tiny, ["decoder_embed"]) == ["decoder_embed"]
    assert set(resolve_lora_targets(dust3r_tiny, ["mlp.fc1"])) == {n for n in _module_names(dust3r_tiny)
                                                                      if n.endswith("mlp.fc1")}
    assert resolve_lora_targets(dust3r_tiny, r"dec_blocks2\.1\.attn\.qkv") == ["dec_blocks2.1.attn.qkv"]


def test_training_moves_the_outputs(dust3r_tiny, images):
    expected = dust3r_tiny(images).points.detach()
    model = geoadapt.attach_lora(dust3r_tiny, dropout=0.0)
    optimizer = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=1.0)
    model(images).points.square().mean().backward()
    optimizer.step()
    assert not torch.allclose(model(images).points, expected)


def test_config_object_equals_keyword_arguments(dust3r_tiny):
    model = geoadapt.attach_lora(dust3r_tiny, config=LoraAdapterConfig(rank=8, targets="attention+mlp"))
    assert geoadapt.model_state(model).adapters["lora"].config.rank == 8 and any("mlp" in n for n in lora_targets(model))


@pytest.mark.parametrize("arguments, message", [
    ({"targets": "no_such_module"}, "match no module"),
    ({"targets": "colonadaptr"}, "Did you mean 'colonadapter'"),
    ({"targets": ["nothing.here"]}, "match no module"),
    ({"targets": "enc_blocks.(("}, "nor a valid regex"),
    ({"layers": 0}, r"1\.\.2"),
    ({"layers": 3}, r"1\.\.2"),
    ({"layers": [2]}, r"0\.\.1"),
    ({"rank": 0}, "rank"),
    ({"dropout": 1.0}, "dropout"),
])
def test_bad_arguments_name_what_is_expected(dust3r_tiny, arguments, message):
    with pytest.raises(ValueError, match=message):
        geoadapt.attach_lora(dust3r_tiny, **arguments)


def test_attaching_twice_or_mixing_config_and_arguments_errors(dust3r_tiny):
    with pytest.raises(ValueError, match="not both"):
        geoadapt.attach_lora(dust3r_tiny, rank=4, config=LoraAdapterConfig())
    geoadapt.attach_lora(dust3r_tiny)
    with pytest.raises(ValueError, match="attached to this Dust3rBackbone already"):
        geoadapt.attach_lora(dust3r_tiny)


def test_both_adapters_are_registered_as_records():
    from geoadapt.adapters import adapter_spec

    lora, drm = adapter_spec("lora"), adapter_spec("drm")
    assert lora.attach is geoadapt.attach_lora and drm.attach is geoadapt.attach_drm
    assert lora.key_prefix == "lora_" and drm.key_prefix == "drm"
    assert lora.merge is not None and drm.merge is None  # only LoRA folds into the base weights


def test_a_plain_module_is_refused():
    with pytest.raises(TypeError, match="GeometryBackbone"):
        geoadapt.attach_lora(nn.Linear(2, 2))
