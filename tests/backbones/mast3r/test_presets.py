"""Loading MASt3R checkpoints: official .pth with args.model, Hugging Face folders, key lists and refusals."""

import argparse
import json

import pytest
import torch
from safetensors.torch import save_file

import geoadapt
from geoadapt.backbones.mast3r import Mast3rBackbone
from geoadapt.backbones.mast3r.presets import PRESETS
from geoadapt.weights import CheckpointError

from .golden import KEYS, load_case


@pytest.fixture(scope="module")
def official_pth(tmp_path_factory):
    meta, _, weights, _, _ = load_case()
    path = tmp_path_factory.mktemp("mast3r") / "checkpoint-final.pth"
    args = argparse.Namespace(model=meta["model_string"].replace("PatchEmbedDust3R", "ManyAR_PatchEmbed"), lr=1e-4)
    torch.save({"model": weights, "args": args, "epoch": 7}, path)
    return path


def _check_view1_desc(model):
    _, _, _, inputs, outputs = load_case()
    with torch.no_grad():
        res1, _ = model.forward_official(inputs["view1.img"], inputs["view2.img"])
    torch.testing.assert_close(res1["desc"], outputs["view1.desc"], rtol=1e-4, atol=1e-4)


def test_the_official_key_list_is_the_released_model():
    """Keys, shapes and order of MASt3R_ViTLarge_BaseDecoder_512_catmlpdpt_metric (built on the meta device)."""
    official = json.loads(KEYS.read_text())["state_dict"]
    with torch.device("meta"):
        model = Mast3rBackbone(PRESETS["mast3r_vitl_512_catmlpdpt_metric"])
    assert [(k, list(v.shape)) for k, v in model.state_dict().items()] == [(e["key"], e["shape"]) for e in official]


def test_official_pth_builds_what_args_model_describes(official_pth):
    model = geoadapt.create_backbone("mast3r", pretrained=str(official_pth))
    assert isinstance(model, Mast3rBackbone) and model.preset == "mast3r_tiny"
    _check_view1_desc(model)
    _check_view1_desc(geoadapt.create_backbone("mast3r_tiny", pretrained=str(official_pth)))


def test_the_preset_refuses_another_model_naming_the_difference(official_pth):
    with pytest.raises(CheckpointError, match="does not fit preset 'mast3r_vitl_512_catmlpdpt_metric'.*enc_embed_dim"):
        geoadapt.create_backbone("mast3r_vitl_512_catmlpdpt_metric", pretrained=str(official_pth))


def test_hugging_face_folder_without_aliases_loads(tmp_path):
    meta, kwargs, weights, _, _ = load_case()
    canonical = {key: value for key, value in weights.items() if ".layer_rn." not in key}
    save_file(canonical, str(tmp_path / "model.safetensors"))
    config = {**{k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}}
    (tmp_path / "config.json").write_text(json.dumps(config))  # infinities become the JSON token Infinity
    assert "Infinity" in (tmp_path / "config.json").read_text()
    _check_view1_desc(geoadapt.create_backbone("mast3r", pretrained=str(tmp_path)))


def test_a_dust3r_checkpoint_is_refused_by_the_mast3r_family(tmp_path):
    state = geoadapt.create_backbone("dust3r_tiny").state_dict()
    args = argparse.Namespace(model="AsymmetricCroCo3DStereo(enc_embed_dim=96, enc_depth=2, enc_num_heads=4, "
                                    "dec_embed_dim=64, dec_depth=2, dec_num_heads=4)")
    torch.save({"model": state, "args": args}, tmp_path / "dust3r.pth")
    with pytest.raises(CheckpointError, match="only AsymmetricMASt3R"):
        geoadapt.create_backbone("mast3r", pretrained=str(tmp_path / "dust3r.pth"))


def test_missing_descriptor_weights_are_named(tmp_path):
    meta, _, weights, _, _ = load_case()
    trimmed = {k: v for k, v in weights.items() if not k.startswith("downstream_head2.head_local_features.fc2")}
    torch.save({"model": trimmed, "args": argparse.Namespace(model=meta["model_string"])}, tmp_path / "cut.pth")
    with pytest.raises(CheckpointError, match=r"2 missing: downstream_head2.head_local_features.fc2.weight"):
        geoadapt.create_backbone("mast3r", pretrained=str(tmp_path / "cut.pth"))
