"""Export: LoRA merged, trained base weights folded in, written in the official format the official loader reads."""

import argparse
import json

import pytest
import torch
from safetensors import safe_open

import geoadapt
from geoadapt.export import export_model, export_run, load_exported
from geoadapt.run import build_model, save_run



def _adapted(preset, **lora):
    """``preset`` with LoRA whose B matrices and a head moved, as training moves them."""
    model = geoadapt.attach_lora(geoadapt.create_backbone(preset), **lora)
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if "lora_B" in name:
                parameter.add_(0.05 * torch.randn_like(parameter))
            elif name.startswith(("downstream_head1.", "point_head.")):  # a trained base subset
                parameter.mul_(1 + 0.01 * torch.randn_like(parameter))
    return model.eval()


def _same_outputs(first, second, images):
    """Equal within float32 round-off: merging changes the order of the sums (W x + B A x vs (W + B A) x)."""
    with torch.no_grad():
        a, b = first(images), second(images)
    for ours, theirs in ((a.points, b.points), (a.conf, b.conf)):
        torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-5 * float(theirs.abs().max()))


def test_dust3r_pth_is_read_by_the_official_style_loader_with_the_adapted_outputs(tmp_path, reference_dir):
    model = _adapted("dust3r_tiny_dpt", rank=4, dropout=0.0)
    path = export_model(model, tmp_path / "adapted.pth", "dust3r-pth")
    with torch.serialization.safe_globals([argparse.Namespace]):
        payload = torch.load(path, map_location="cpu", weights_only=True)
    assert set(payload) == {"args", "model"} and payload["args"].model.startswith("AsymmetricCroCo3DStereo(")
    official = json.loads((reference_dir / "dust3r" / "golden_dpt_tiny.meta.json").read_text())
    assert set(payload["model"]) == {entry["key"] for entry in official["state_dict_manifest"]}
    _same_outputs(geoadapt.create_backbone("dust3r", pretrained=str(path)), model, torch.rand(1, 2, 3, 32, 32))


def test_vggt_export_has_the_official_keys_and_the_adapted_outputs(tmp_path):
    model = _adapted("vggt_tiny", rank=4, dropout=0.0)
    path = export_model(model, tmp_path / "model.pt", "vggt")
    state = torch.load(path, map_location="cpu", weights_only=True)
    assert set(state) == set(geoadapt.create_backbone("vggt_tiny").state_dict())
    _same_outputs(geoadapt.create_backbone("vggt_tiny", pretrained=str(path)), model, torch.rand(1, 2, 3, 28, 28))


def test_a_run_with_the_drm_is_exported_in_the_geoadapt_format_with_a_warning(tmp_path):
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused"])
    model = build_model(recipe).eval()
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if parameter.requires_grad:
                parameter.add_(0.05 * torch.randn_like(parameter))
    save_run(model, recipe, tmp_path / "run")
    with pytest.warns(UserWarning, match="cannot hold the DetailRestorationModule"):
        path = export_run(tmp_path / "run", tmp_path / "adapted.pth", "dust3r-pth")
    assert path == tmp_path / "adapted.safetensors" and not (tmp_path / "adapted.pth").exists()
    with safe_open(str(path), framework="pt") as handle:
        assert not any(".base_layer." in key or "lora_" in key for key in handle.keys())
    _same_outputs(load_exported(path), model, torch.rand(1, 2, 3, 64, 64))


def test_plain_safetensors_export_loads_with_create_backbone(tmp_path):
    model = _adapted("dust3r_tiny", rank=4, dropout=0.0)
    path = export_model(model, tmp_path / "adapted.safetensors")
    _same_outputs(geoadapt.create_backbone("dust3r_tiny", pretrained=str(path)), model, torch.rand(1, 2, 3, 32, 32))
    assert "lora" in geoadapt.model_state(model).adapters  # the user's model is left as it was: a copy is merged


def test_an_official_format_of_another_family_is_refused(tmp_path):
    with pytest.raises(ValueError, match="official vggt checkpoint, but the model is a dust3r"):
        export_model(geoadapt.create_backbone("dust3r_tiny"), tmp_path / "x.pt", "vggt")
    with pytest.raises(ValueError, match="unknown export format"):
        export_model(geoadapt.create_backbone("dust3r_tiny"), tmp_path / "x.pt", "onnx")
