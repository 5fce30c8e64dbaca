"""Fixtures of the evaluation tests: the ``toy_plane`` stand-in data set and an oracle backbone."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

from geoadapt.backbone import GeometryBackbone
from geoadapt.geometry import depth_to_points, se3_inverse, transform_points
from geoadapt.output import GeometryOutput


def load_toy_scene():
    """tests/eval/toy_scene.py as a module (registers the ``toy_plane`` data set)."""
    if "geoadapt_test_toy_scene" not in sys.modules:
        spec = importlib.util.spec_from_file_location("geoadapt_test_toy_scene",
                                                      Path(__file__).with_name("toy_scene.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
    return sys.modules["geoadapt_test_toy_scene"]


@pytest.fixture(autouse=True)
def _one_thread():
    with load_toy_scene().one_thread():
        yield


class OracleBackbone(GeometryBackbone):
    """Answers with the ground truth of the frames it recognises (exact image match): a perfect pair model, or a
    perfect multi-view one with poses (``world_from_cam``, view 0's camera as the world) for any number of views."""

    family = "oracle"

    def __init__(self, dataset, scale: float = 1.0) -> None:
        super().__init__()
        self.anchor = torch.nn.Parameter(torch.zeros(()))  # gives the model a device
        self.scale = scale
        self.frames = {}
        for item in range(len(dataset)):
            sample = dataset[item]
            for view in range(len(sample["images"])):
                self.frames[self._key(sample["images"][view])] = (
                    sample["depth"][view].double(), sample["K"][view].double(), sample["world_from_cam"][view].double())

    @staticmethod
    def _key(image):
        return image.detach().cpu().numpy().tobytes()

    @property
    def patch_size(self) -> int:
        return 16

    def forward(self, images):
        points, poses = [], []
        for pair in images:
            truth = [self.frames[self._key(view)] for view in pair]
            reference = truth[0][2]
            poses.append(torch.stack([se3_inverse(reference) @ pose for _, _, pose in truth]))
            points.append(torch.stack([transform_points(pose[None], depth_to_points(depth[None], K[None]))[0]
                                       for pose, (depth, K, _) in zip(poses[-1], truth)]))
        points = self.scale * torch.stack(points).float()
        world_from_cam = torch.stack(poses)
        world_from_cam[..., :3, 3] *= self.scale
        # DUSt3R-style confidences are >= 1 and aligners weight by their log: 2 everywhere. Poses as π³ / VGGT give.
        return GeometryOutput(points=points, conf=torch.full(points.shape[:-1], 2.0),
                              world_from_cam=world_from_cam.float())


@pytest.fixture(scope="session")
def toy_scene():
    return load_toy_scene()


@pytest.fixture(scope="session")
def oracle_factory():
    return OracleBackbone


@pytest.fixture(scope="session")
def synthetic_colon(tmp_path_factory):
    """Two rendered 8-frame 64x64 colon sequences in the SimCol3D layout: ``(root, rendered sequences)``."""
    root = tmp_path_factory.mktemp("simcol")
    with load_toy_scene().one_thread():
        return root, load_toy_scene().write_synthetic_colon(root)
