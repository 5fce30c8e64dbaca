"""Fixtures of the inference tests: frames of the ``toy_plane`` scene written as files (tests/eval/toy_scene.py)."""

import importlib.util
import sys
from pathlib import Path

import pytest


def _toy_scene():
    name = "geoadapt_test_toy_scene"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).parents[1] / "eval" / "toy_scene.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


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
