"""Fixtures of the trainer tests: the stand-in components (registered once) and a recipe built on them."""

import json
from pathlib import Path

import pytest
import yaml
from module_files import load_module_once

STANDINS_PATH = Path(__file__).with_name("standins.py")


def _load_standins():
    return load_module_once("geoadapt_test_standins", STANDINS_PATH)


@pytest.fixture(scope="package")
def standins():
    return _load_standins()


def _read_train_log(out_dir):
    """``{step: record}`` of train_log.jsonl, the last record of a step winning (a resumed run rewrites some)."""
    records = {}
    for line in (Path(out_dir) / "train_log.jsonl").read_text().splitlines():
        record = json.loads(line)
        records[record["step"]] = record
    return records


@pytest.fixture
def read_train_log():
    return _read_train_log


def toy_recipe(**train):
    """A recipe mapping on the stand-ins; ``train`` keys override the train section."""
    return {
        "backbone": {"name": "toy_backbone", "config": {"width": 16, "patch": 4}},
        "adapters": [{"toy_injector": {}}],
        "objective": {"name": "toy_objective"},
        "data": {"name": "toy_frames", "split": "train", "val_split": "val", "image_size": [16, 16], "length": 16},
        "train": {"steps": 6, "batch_size": 2, "lr": 1.0e-2, "checkpoint_every": 3, "log_every": 1,
                  "device": "cpu", **train},
        "eval": {"val_batches": 1, "image_batch": 2},
    }


@pytest.fixture
def write_recipe(tmp_path, standins):
    def write(name="toy", **train):
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(toy_recipe(**train)))
        return path

    return write


@pytest.fixture(scope="package")
def synthetic_colon_root(tmp_path_factory):
    """A tiny synthetic colon set in the SimCol3D layout: S1, S2 (colonadapter_tiny's training split), S5 (its
    validation split), 6 frames of 64x64 each, one camera folder per sequence (their intrinsics differ)."""
    from geoadapt.data import write_simcol_sequence
    from geoadapt.data.synthetic import render_colon_sequence

    root = tmp_path_factory.mktemp("synthetic_colon")
    for seed, name in ((1, "S1"), (2, "S2"), (5, "S5")):
        sequence = render_colon_sequence(seed, 6, 64, 64)
        write_simcol_sequence(root / f"SyntheticColon_{name}", name, sequence.images, sequence.depth,
                              sequence.world_from_cam, sequence.K[0])  # K is per frame and constant
    return root
