"""``benchmarks/graft_head.py``: a linear-head model's encoder and decoders under a fresh light DPT head."""

import sys

import pytest
import torch
from safetensors.torch import save_model

import geoadapt
from geoadapt.weights import CheckpointError

BODY = dict(img_size=64, enc_embed_dim=48, enc_depth=2, enc_num_heads=4, dec_embed_dim=32, dec_depth=4,
            dec_num_heads=4)
LIGHT_DPT = dict(head_type="dpt", dpt_layer_dims=[8, 8, 16, 16], dpt_feature_dim=16)


@pytest.fixture(scope="module")
def graft(load_benchmark):
    return load_benchmark("graft_head")


def test_the_file_carries_the_body_over_and_keeps_the_new_heads(graft, tmp_path, monkeypatch):
    source = geoadapt.create_backbone("dust3r", head_type="linear", **BODY)
    save_model(source, str(tmp_path / "linear.safetensors"))
    (tmp_path / "recipe.yaml").write_text(
        "base: pretrain_mini\nbackbone: {name: dust3r, config: {img_size: 64, enc_embed_dim: 48, enc_depth: 2, "
        "enc_num_heads: 4, dec_embed_dim: 32, dec_depth: 4, dec_num_heads: 4, head_type: dpt, "
        "dpt_layer_dims: [8, 8, 16, 16], dpt_feature_dim: 16}}\n")
    monkeypatch.setattr(sys, "argv", ["graft_head.py", str(tmp_path / "linear.safetensors"), "--recipe",
                                      str(tmp_path / "recipe.yaml"), "--out", str(tmp_path / "dpt.safetensors")])
    graft.main()
    # bare weights: the heads' count is not in their shapes
    grafted = geoadapt.create_backbone("dust3r", pretrained=str(tmp_path / "dpt.safetensors"), enc_num_heads=4,
                                       dec_num_heads=4)
    assert grafted.config["head_type"] == "dpt" and list(grafted.config["dpt_layer_dims"]) == [8, 8, 16, 16]
    torch.manual_seed(0)  # the script's default seed: the heads are the new backbone's own initialisation
    fresh = geoadapt.create_backbone("dust3r", **BODY, **LIGHT_DPT).state_dict()
    kept = source.state_dict()
    for key, value in grafted.state_dict().items():
        expected = fresh[key] if key.startswith(graft.HEADS) else kept[key]
        assert torch.equal(value, expected), key
    with torch.no_grad():
        assert torch.isfinite(grafted.eval()(torch.rand(1, 2, 3, 64, 64)).points).all()


def test_a_body_that_does_not_fit_is_named(graft):
    fresh = geoadapt.create_backbone("dust3r", **BODY, **LIGHT_DPT).state_dict()
    deeper = geoadapt.create_backbone("dust3r", head_type="linear", **{**BODY, "enc_depth": 3}).state_dict()
    with pytest.raises(CheckpointError, match=r"deeper.pt holds beyond the new backbone .*enc_blocks\.2\."):
        graft.graft_heads(deeper, fresh, source="deeper.pt")
    narrower = dict(fresh)
    narrower.pop("enc_norm.weight")
    with pytest.raises(CheckpointError, match=r"lacks 1 encoder / decoder key\(s\): enc_norm.weight"):
        graft.graft_heads(narrower, fresh)
