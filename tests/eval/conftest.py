"""Fixtures of the evaluation tests: the ``toy_plane`` stand-in data set and the shared oracle built on it."""

from pathlib import Path

import pytest
import torch
from module_files import load_module_once


def load_toy_scene():
    """tests/eval/toy_scene.py as a module (registers the ``toy_plane`` data set)."""
    return load_module_once("geoadapt_test_toy_scene", Path(__file__).with_name("toy_scene.py"))


@pytest.fixture(autouse=True)
def _one_thread():
    with load_toy_scene().one_thread():
        yield


@pytest.fixture(scope="package")
def toy_scene():
    return load_toy_scene()


@pytest.fixture(scope="package")
def oracle_factory(oracle_backbone):
    """``oracle_factory(dataset, scale=1.0)``: the shared oracle knowing every frame of ``dataset``, with poses
    (view 0's camera as the world), as a perfect pair or multi-view model."""

    def build(dataset, scale: float = 1.0):
        samples = [dataset[item] for item in range(len(dataset))]
        known = {key: torch.cat([sample[key] for sample in samples]) for key in ("images", "depth", "K",
                                                                                  "world_from_cam")}
        return oracle_backbone(**known, scale=scale, with_poses=True)

    return build


@pytest.fixture(scope="package")
def synthetic_colon(tmp_path_factory):
    """Two rendered 8-frame 64x64 colon sequences in the SimCol3D layout: ``(root, rendered sequences)``."""
    root = tmp_path_factory.mktemp("simcol")
    with load_toy_scene().one_thread():
        return root, load_toy_scene().write_synthetic_colon(root)
