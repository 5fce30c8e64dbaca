"""``benchmarks/export_bundled_weights.py``: a pretraining checkpoint's weights become a file the preset loads."""

import sys

import pytest
import torch

import geoadapt
from geoadapt.train.checkpoint import CHECKPOINT_VERSION, atomic_save
from geoadapt.weights import CheckpointError


@pytest.fixture(scope="module")
def export(load_benchmark):
    return load_benchmark("export_bundled_weights")


def test_the_exported_file_loads_strictly_into_the_preset(export, tmp_path, monkeypatch):
    torch.manual_seed(3)
    model = geoadapt.create_backbone(export.PRESET)
    atomic_save({"version": CHECKPOINT_VERSION, "step": 7, "model": model.state_dict()}, tmp_path / "checkpoint.pt")
    monkeypatch.setattr(sys, "argv", ["export_bundled_weights.py", str(tmp_path / "checkpoint.pt"), "--out",
                                      str(tmp_path / "mini.safetensors")])
    export.main()
    loaded = geoadapt.create_backbone(export.PRESET, pretrained=str(tmp_path / "mini.safetensors"))
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    assert sorted(path.name for path in tmp_path.iterdir()) == ["checkpoint.pt", "mini.safetensors"]  # no temporary


def test_weights_of_another_architecture_are_refused_and_nothing_is_written(export, tmp_path, monkeypatch):
    other = geoadapt.create_backbone("dust3r_tiny")
    atomic_save({"version": CHECKPOINT_VERSION, "step": 1, "model": other.state_dict()}, tmp_path / "checkpoint.pt")
    monkeypatch.setattr(sys, "argv", ["export_bundled_weights.py", str(tmp_path / "checkpoint.pt"), "--out",
                                      str(tmp_path / "mini.safetensors")])
    with pytest.raises(CheckpointError, match="checkpoint.pt"):
        export.main()
    assert not (tmp_path / "mini.safetensors").exists()
