"""Bad weights and checkpoint files: each refused with an error that names the file and says what it is."""

import sys

import pytest
import torch

import geoadapt
from geoadapt.train import Trainer
from geoadapt.weights import CheckpointError


def _good_weights(tmp_path):
    path = tmp_path / "weights.pth"
    torch.save(geoadapt.create_backbone("dust3r_tiny").state_dict(), path)
    return path


def test_an_empty_checkpoint_is_called_empty(tmp_path):
    path = tmp_path / "empty.pth"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError, match=rf"checkpoint {path} is empty \(0 bytes\)"):
        geoadapt.create_backbone("dust3r_tiny", pretrained=path)


def test_a_text_file_renamed_pth_is_called_not_a_checkpoint(tmp_path):
    path = tmp_path / "notes.pth"
    path.write_text("these are not weights\n")
    with pytest.raises(CheckpointError, match=rf"{path} is not a checkpoint: .* b'thes'"):
        geoadapt.create_backbone("dust3r_tiny", pretrained=path)


def test_a_truncated_checkpoint_is_called_truncated(tmp_path):
    path = _good_weights(tmp_path)
    path.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(CheckpointError, match=rf"checkpoint {path} is truncated or damaged \(5000 bytes"):
        geoadapt.create_backbone("dust3r_tiny", pretrained=path)


class _RunsCodeWhenLoaded:
    def __reduce__(self):
        return exec, ("import sys; sys.geoadapt_pickle_ran = True",)


def test_a_code_running_pickle_is_refused_naming_the_object(tmp_path):
    path = tmp_path / "evil.pth"
    torch.save({"model": _RunsCodeWhenLoaded()}, path)
    with pytest.raises(CheckpointError, match=rf"refused to load {path}: it holds objects that could run code when "
                                              r"loaded \((builtins\.)?exec\)"):
        geoadapt.create_backbone("dust3r_tiny", pretrained=path)
    assert not hasattr(sys, "geoadapt_pickle_ran")


def test_mismatched_keys_are_listed(tmp_path):
    path = tmp_path / "other.pth"
    state = geoadapt.create_backbone("dust3r_tiny").state_dict()
    state["extra.weight"] = torch.zeros(1)
    del state[next(iter(state))]
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=r"1 missing: .*\n.*1 unexpected: extra.weight"):
        geoadapt.create_backbone("dust3r_tiny", pretrained=path)


def test_resume_from_a_missing_path_fails_before_any_building(write_recipe, tmp_path, monkeypatch):
    import geoadapt.train.trainer as trainer_module

    def never(*args, **kwargs):
        raise AssertionError("the model was built before the --resume path was checked")

    monkeypatch.setattr(trainer_module, "build_dataset", never)
    monkeypatch.setattr(trainer_module, "build_model", never)
    missing = tmp_path / "nowhere" / "checkpoint.pt"
    with pytest.raises(FileNotFoundError, match=rf"--resume {missing}: no such checkpoint file"):
        Trainer(geoadapt.load_recipe(write_recipe(steps=2)), tmp_path / "run", resume=missing, progress=False)


def test_resume_from_a_partial_checkpoint_names_it_truncated(write_recipe, tmp_path):
    recipe = write_recipe(steps=2)
    Trainer(geoadapt.load_recipe(recipe), tmp_path / "run", progress=False).fit()
    path = tmp_path / "run" / "checkpoint.pt"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=rf"checkpoint {path} is truncated or damaged"):
        Trainer(geoadapt.load_recipe(recipe), tmp_path / "run", resume=path, progress=False)


def test_resume_from_another_recipes_checkpoint_names_the_recipe_and_keys(write_recipe, tmp_path):
    Trainer(geoadapt.load_recipe(write_recipe("first", steps=2)), tmp_path / "first", progress=False).fit()
    other = geoadapt.load_recipe(write_recipe("second", steps=2), ["backbone.config.width=24"])
    with pytest.raises(ValueError) as raised:
        Trainer(other, tmp_path / "second", resume=tmp_path / "first", progress=False)
    message = str(raised.value)
    assert "checkpoint does not fit this model (ToyBackbone)" in message and "of other shapes" in message
    assert "it was made with recipe 'first', which differs from this one ('second') in backbone.config.width" in message
    assert len(message.splitlines()) == 1
