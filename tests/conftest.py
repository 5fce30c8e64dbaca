"""Shared test fixtures. Kept inside tests/ so the source tree never shadows the installed package."""

from pathlib import Path

import pytest
import torch

from geoadapt.backbone_base import GeometryBackbone
from geoadapt.geometry import depth_to_points, se3_inverse, transform_points
from geoadapt.output import GeometryOutput

REPO_ROOT = Path(__file__).resolve().parents[1]
REFERENCE_DIR = REPO_ROOT / "tests" / "reference"


@pytest.fixture(autouse=True)
def _seed_everything():
    torch.manual_seed(0)


@pytest.fixture(autouse=True, scope="package")
def _one_thread():
    """Two threads on a shared 2-core machine spin against each other: small models run about 10x faster on one."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="package")
def reference_dir() -> Path:
    """``tests/reference``: data made with the official implementations, one folder per family (see its READMEs)."""
    return REFERENCE_DIR


class OracleBackbone(GeometryBackbone):
    """A perfect geometry model for tests: it recognises each input view among known frames (the nearest image)
    and returns their exact point maps in view 0's frame (confidence 2), for pairs or any number of views.

    Args:
        images: ``[N, 3, H, W]`` the known frames; depth ``[N, H, W]``, K ``[N, 3, 3]``, world_from_cam
            ``[N, 4, 4]`` their ground truth.
        scale: a global scale on the points (and the translations of the poses).
        with_poses: also return ``world_from_cam`` relative to view 0, as a multi-view model does.
    """

    family = "oracle"

    def __init__(self, images, depth, K, world_from_cam, *, scale: float = 1.0, with_poses: bool = False) -> None:
        super().__init__()
        self.frames = images.detach().float()
        self.frame_points = depth_to_points(depth.double().clamp_min(1e-3), K.double())
        self.world_from_cam = world_from_cam.double()
        self.scale, self.with_poses = scale, with_poses
        self.gain = torch.nn.Parameter(torch.ones(()))  # something to train, and the model's device

    @property
    def patch_size(self) -> int:
        return 16

    def _index(self, image):
        return int((self.frames - image.detach().float()).abs().flatten(1).mean(1).argmin())

    def forward(self, images):
        points, poses = [], []
        for views in images:
            indices = [self._index(view) for view in views]
            poses.append(se3_inverse(self.world_from_cam[indices[0]])[None] @ self.world_from_cam[indices])
            points.append(transform_points(poses[-1], self.frame_points[indices]))
        points = self.scale * torch.stack(points).float() * self.gain
        world_from_cam = torch.stack(poses)
        world_from_cam[..., :3, 3] *= self.scale
        return GeometryOutput(points=points, conf=torch.full(points.shape[:-1], 2.0),
                              world_from_cam=world_from_cam.float() if self.with_poses else None)


@pytest.fixture(scope="package")
def oracle_backbone():
    """The :class:`OracleBackbone` class: ``oracle_backbone(images, depth, K, world_from_cam, scale=, with_poses=)``."""
    return OracleBackbone


def _assert_same_outputs(actual, expected, atol: float = 0.0) -> None:
    """Every tensor field of two GeometryOutputs agrees to ``atol`` (infinities in the same places)."""
    for name, value in vars(expected).items():
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(getattr(actual, name), value, atol=atol, rtol=0, msg=lambda m: f"{name}: {m}")
    for name, value in expected.extras.items():  # e.g. MASt3R's descriptors, π³'s official poses
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(actual.extras[name], value, atol=atol, rtol=0, msg=lambda m: f"{name}: {m}")


@pytest.fixture(scope="package")
def assert_same_outputs():
    """``assert_same_outputs(actual, expected, atol=0.0)`` for two GeometryOutputs, extras included."""
    return _assert_same_outputs
