import pytest
import torch

from geoadapt import GeometryOutput
from geoadapt.checks import ShapeError


def test_geometry_output_checks_shapes():
    out = GeometryOutput(points=torch.zeros(2, 3, 4, 5, 3), conf=torch.ones(2, 3, 4, 5),
                         world_from_cam=torch.eye(4).expand(2, 3, 4, 4))
    assert out.num_views == 3 and out.image_size == (4, 5)
    assert out.view(1)["points"].shape == (2, 4, 5, 3) and out.view(1)["depth"] is None
    with pytest.raises(ShapeError, match="GeometryOutput.conf"):
        GeometryOutput(points=torch.zeros(2, 3, 4, 5, 3), conf=torch.ones(2, 3, 4, 6))
    with pytest.raises(ShapeError, match="GeometryOutput.intrinsics"):
        GeometryOutput(points=torch.zeros(1, 2, 4, 5, 3), conf=torch.ones(1, 2, 4, 5), intrinsics=torch.eye(3))


def test_detach():
    points = torch.zeros(1, 2, 4, 5, 3, requires_grad=True)
    out = GeometryOutput(points=points * 2, conf=torch.ones(1, 2, 4, 5))
    assert out.points.requires_grad and not out.detach().points.requires_grad
