"""Fixtures of the inference tests: frames of the ``toy_plane`` scene written as files (tests/eval/toy_scene.py)."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

from geoadapt.backbone import GeometryBackbone
from geoadapt.geometry import depth_to_points, se3_inverse, transform_points
from geoadapt.output import GeometryOutput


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


class OraclePairs(GeometryBackbone):
    """A pair model that returns the exact point maps of the rendered clip (frames recognised by their pixels)."""

    family = "oracle"

    def __init__(self, clip):
        super().__init__()
        self.images = torch.from_numpy(clip.images).permute(0, 3, 1, 2)
        self.poses = torch.from_numpy(clip.world_from_cam).float()
        K = torch.from_numpy(clip.K).float()
        self.cam_points = depth_to_points(torch.from_numpy(clip.depth).clamp_min(1e-3), K)
        self.anchor = torch.nn.Parameter(torch.zeros(1))

    def _frame(self, image):
        return int((self.images - image).abs().flatten(1).mean(1).argmin())

    def forward(self, images):
        points = []
        for pair in images:
            i, j = self._frame(pair[0]), self._frame(pair[1])
            i_from_j = se3_inverse(self.poses[i][None]) @ self.poses[j][None]
            points.append(torch.stack([self.cam_points[i], transform_points(i_from_j, self.cam_points[j][None])[0]]))
        points = torch.stack(points)
        return GeometryOutput(points=points, conf=torch.full(points.shape[:-1], 3.0))


@pytest.fixture
def oracle_pairs():
    """``oracle_pairs(clip)``: a pair model returning the exact point maps of a rendered ``SyntheticSequence``."""
    return OraclePairs
