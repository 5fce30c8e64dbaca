"""Loading π³ checkpoints: the official folder and bare files, strictly and without running pickle code."""

import json

import pytest
import torch
from safetensors.torch import load_file, save_file

import geoadapt
from geoadapt.backbones.pi3 import PI3_TINY_CONFIG, Pi3Backbone
from geoadapt.weights import CheckpointError

from .golden import REFERENCE, WEIGHTS, load_case


@pytest.fixture(scope="module")
def expected():
    _, inputs, outputs = load_case()
    return inputs["images"], outputs["local_points"]


def _check(model, expected):
    images, local_points = expected
    with torch.no_grad():
        torch.testing.assert_close(model.forward_official(images)["local_points"], local_points, rtol=1e-4, atol=1e-4)


def test_the_official_key_list_is_the_default_model():
    """Every key and shape of the released checkpoint, top-level modules in its order (built on the meta device)."""
    official = json.loads((REFERENCE / "keys_pi3.json").read_text())["state_dict"]
    with torch.device("meta"):
        model = Pi3Backbone()
    ours = {key: list(value.shape) for key, value in model.state_dict().items()}
    assert ours == {entry["key"]: entry["shape"] for entry in official}
    assert len(ours) == 1210

    def modules(keys):
        return list(dict.fromkeys(key.split(".")[0] for key in keys))

    assert modules(ours) == modules(entry["key"] for entry in official)


def test_official_folder_with_config_json_loads(tmp_path, expected):
    (tmp_path / "config.json").write_text(json.dumps({"pos_type": "rope100", "decoder_size": "large"}))
    save_file(load_file(str(WEIGHTS)), str(tmp_path / "model.safetensors"))
    _check(geoadapt.create_backbone("pi3_tiny", pretrained=str(tmp_path)), expected)


def test_file_without_the_normalisation_buffers_loads(tmp_path, expected):
    weights = load_file(str(WEIGHTS))
    del weights["image_mean"], weights["image_std"]
    save_file(weights, str(tmp_path / "weights.safetensors"))
    model = geoadapt.create_backbone("pi3_tiny", pretrained=str(tmp_path / "weights.safetensors"))
    _check(model, expected)
    assert model.image_std.flatten().tolist() == pytest.approx([0.229, 0.224, 0.225])


def test_pth_state_dict_loads_with_weights_only(tmp_path, expected):
    torch.save({"model": load_file(str(WEIGHTS))}, tmp_path / "pi3.pth")
    _check(geoadapt.create_backbone("pi3_tiny", pretrained=str(tmp_path / "pi3.pth")), expected)


@pytest.mark.parametrize("change, match", [
    (lambda w: w.pop("decoder.0.attn.q_norm.weight"), r"1 missing: decoder.0.attn.q_norm.weight"),
    (lambda w: w.update({"encoder.mask_token": torch.zeros(1, 64)}), r"1 unexpected: encoder.mask_token"),
    (lambda w: w.update({"point_head.proj.weight": torch.zeros(588, 16)}),
     r"shape mismatch: point_head.proj.weight: checkpoint \[588, 16\] vs model \[588, 32\]"),
])
def test_misfit_files_name_the_keys(tmp_path, change, match):
    weights = load_file(str(WEIGHTS))
    change(weights)
    save_file(weights, str(tmp_path / "bad.safetensors"))
    with pytest.raises(CheckpointError, match=match):
        geoadapt.create_backbone("pi3_tiny", pretrained=str(tmp_path / "bad.safetensors"))


def test_code_running_pickle_is_refused_without_running(tmp_path):
    class Payload:
        def __reduce__(self):
            return (exec, ("raise SystemExit('pickle code ran')",))

    torch.save({"model": Payload()}, tmp_path / "evil.pth")
    with pytest.raises(CheckpointError, match="refused to load"):
        geoadapt.create_backbone("pi3_tiny", pretrained=str(tmp_path / "evil.pth"))


def test_the_tiny_preset_is_the_golden_architecture():
    meta, _, _ = load_case()
    model = geoadapt.create_backbone("pi3_tiny")
    assert model.config == geoadapt.create_backbone("pi3", **meta["config"]).config
    assert sum(p.numel() for p in model.parameters()) == meta["num_parameters"]
    assert PI3_TINY_CONFIG["decoder"]["depth"] == 4 and model.preset == "pi3_tiny"
