"""The run folder: a model with trained base weights and adapters comes back exactly; incomplete folders are refused."""

import json

import pytest
import torch
from safetensors.torch import load_file, save_file

import geoadapt
from geoadapt.run import build_model, load_run, open_run, save_run
from geoadapt.weights import CheckpointError

HEADS = "downstream_head1.*"


@pytest.fixture
def pretrained_file(tmp_path):
    """Base weights of ``dust3r_tiny`` in a file, as a user's official checkpoint would be."""
    path = tmp_path / "dust3r_tiny.safetensors"
    save_file({k: v.contiguous() for k, v in geoadapt.create_backbone("dust3r_tiny").state_dict().items()}, str(path))
    return path


def _recipe(*overrides):
    """colonadapter_tiny (dust3r_tiny + LoRA + DRM) with ``overrides``."""
    return geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused", *overrides])


def _trained(recipe):
    """The recipe's model with every trainable parameter moved, as training would."""
    model = build_model(recipe)
    with torch.no_grad():
        for parameter in model.parameters():
            if parameter.requires_grad:
                parameter.add_(0.05 * torch.randn_like(parameter))
    return model.eval()


def _outputs(model, images):
    with torch.no_grad():
        output = model(images)
    return output.points, output.conf


@pytest.fixture
def images():
    return torch.rand(1, 2, 3, 64, 64)


def test_trained_heads_beside_lora_and_drm_come_back_exactly(tmp_path, pretrained_file, images):
    recipe = _recipe(f"backbone.pretrained={pretrained_file}", f"backbone.trainable=[{HEADS}]")
    model = _trained(recipe)
    save_run(model, recipe, tmp_path / "run")

    manifest = json.loads((tmp_path / "run" / "run.json").read_text())
    assert manifest["base_stored"] == "trained" and manifest["pretrained"]["path"] == str(pretrained_file.resolve())
    stored = load_file(str(tmp_path / "run" / "backbone.safetensors"))
    assert stored and all(key.startswith("downstream_head1.") for key in stored)  # backbone names, no base_layer
    restored = load_run(tmp_path / "run")
    assert not restored.training and geoadapt.model_state(restored).recipe.name == recipe.name
    for ours, theirs in zip(_outputs(restored, images), _outputs(model, images)):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=0)
    # Adapters alone (the old evaluation path) leave the heads untrained: the run's heads are what differ.
    adapters_only = build_model(recipe, adapter_file=tmp_path / "run" / "adapters.safetensors").eval()
    assert not torch.allclose(_outputs(adapters_only, images)[0], _outputs(model, images)[0])


def test_a_base_from_random_weights_is_stored_whole_under_the_official_names(tmp_path, images):
    recipe = _recipe()  # backbone.pretrained: null
    model = _trained(recipe)
    save_run(model, recipe, tmp_path / "run")
    assert json.loads((tmp_path / "run" / "run.json").read_text())["base_stored"] == "all"
    base = geoadapt.create_backbone("dust3r_tiny", pretrained=str(tmp_path / "run" / "backbone.safetensors"))
    assert set(base.state_dict()) == set(load_file(str(tmp_path / "run" / "backbone.safetensors")))
    for ours, theirs in zip(_outputs(load_run(tmp_path / "run"), images), _outputs(model, images)):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=0)


@pytest.mark.parametrize("removed", ["run.json", "adapters.safetensors", "backbone.safetensors", "recipe.yaml"])
def test_an_incomplete_run_folder_is_refused_naming_the_missing_file(tmp_path, pretrained_file, removed):
    recipe = _recipe(f"backbone.pretrained={pretrained_file}", f"backbone.trainable=[{HEADS}]")
    save_run(build_model(recipe), recipe, tmp_path / "run")
    (tmp_path / "run" / removed).unlink()
    with pytest.raises(CheckpointError, match=f"incomplete: .*{removed}"):
        open_run(tmp_path / "run")


def test_missing_or_replaced_base_weights_are_refused(tmp_path, pretrained_file):
    recipe = _recipe(f"backbone.pretrained={pretrained_file}")
    save_run(build_model(recipe), recipe, tmp_path / "run")
    save_file({"x": torch.zeros(3)}, str(pretrained_file))
    with pytest.raises(CheckpointError, match="another file is at that path"):
        open_run(tmp_path / "run")
    pretrained_file.unlink()
    with pytest.raises(CheckpointError, match=f"{pretrained_file}.*do not exist"):
        open_run(tmp_path / "run")
