"""Fixtures of the inference tests: frames of the ``toy_plane`` scene written as files (tests/eval/toy_scene.py)."""

from pathlib import Path

import pytest
import torch
from module_files import load_module_once


def _toy_scene():
    return load_module_once("geoadapt_test_toy_scene", Path(__file__).parents[1] / "eval" / "toy_scene.py")


@pytest.fixture(autouse=True)
def _one_thread():
    with _toy_scene().one_thread():
        yield


@pytest.fixture
def toy_scene():
    """tests/eval/toy_scene.py as a module (renderers, ``write_recipe``)."""
    return _toy_scene()


@pytest.fixture
def frame_folder(tmp_path):
    """Six non-square (48 x 64) rendered frames in a folder."""
    _toy_scene().write_frames(tmp_path / "frames", 6)
    return tmp_path / "frames"


@pytest.fixture
def colon_folder(tmp_path):
    """Six rendered 64 x 64 synthetic colon frames (the data package's renderer) in a folder."""
    return _toy_scene().write_colon_frames(tmp_path / "colon")


@pytest.fixture
def oracle_pairs(oracle_backbone):
    """``oracle_pairs(clip)``: the shared oracle as a pair model returning the exact point maps of a rendered
    ``SyntheticSequence``."""

    def build(clip):
        return oracle_backbone(torch.from_numpy(clip.images).permute(0, 3, 1, 2), torch.from_numpy(clip.depth),
                               torch.from_numpy(clip.K).float().expand(len(clip.images), 3, 3),
                               torch.from_numpy(clip.world_from_cam).float())

    return build
