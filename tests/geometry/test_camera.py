import pytest
import torch

from geoadapt.checks import ShapeError
from geoadapt.geometry import (
    depth_to_points,
    intrinsics_from_focal,
    pixel_grid,
    points_to_depth,
    project,
    transform_points,
)


def test_pixel_grid_is_column_row_integer_index():
    grid = pixel_grid(3, 4, dtype=torch.float64)
    assert grid.shape == (3, 4, 2)
    assert grid[2, 1].tolist() == [1.0, 2.0]
    assert grid[0, 0].tolist() == [0.0, 0.0]


def test_intrinsics_default_principal_point_is_image_centre():
    K = intrinsics_from_focal(torch.tensor([100.0, 50.0]), height=6, width=8)
    assert K.shape == (2, 3, 3)
    assert K[1].tolist() == [[50.0, 0.0, 4.0], [0.0, 50.0, 3.0], [0.0, 0.0, 1.0]]
    K = intrinsics_from_focal(torch.tensor([100.0]), 6, 8, pp=torch.tensor([[1.5, 2.5]]))
    assert K[0, :2, 2].tolist() == [1.5, 2.5]


def test_depth_to_points_then_project_round_trips():
    depth = torch.rand(2, 5, 7, dtype=torch.float64) + 0.5
    K = intrinsics_from_focal(torch.tensor([20.0, 35.0], dtype=torch.float64), 5, 7)
    points = depth_to_points(depth, K)
    assert points.shape == (2, 5, 7, 3)
    assert torch.allclose(points_to_depth(points), depth)
    uv, z = project(points, K)
    assert torch.allclose(uv, pixel_grid(5, 7, dtype=torch.float64).expand(2, 5, 7, 2), atol=1e-12)
    assert torch.allclose(z, depth)
    # x = (u - cx) z / f at one pixel.
    assert points[1, 4, 0, 0].item() == pytest.approx((0 - 3.5) * depth[1, 4, 0].item() / 35.0)


def test_transform_points_matches_homogeneous_matmul():
    transform = torch.randn(2, 4, 4, dtype=torch.float64)
    transform[:, 3] = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    points = torch.randn(2, 3, 5, 3, dtype=torch.float64)
    homogeneous = torch.cat([points, torch.ones_like(points[..., :1])], -1)
    expected = torch.einsum("bij,bhwj->bhwi", transform, homogeneous)[..., :3]
    assert torch.allclose(transform_points(transform, points), expected)


def test_project_is_differentiable():
    points = (torch.rand(1, 4, 3, dtype=torch.float64) + torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    points.requires_grad_(True)
    K = intrinsics_from_focal(torch.tensor([10.0], dtype=torch.float64), 4, 4)
    assert torch.autograd.gradcheck(lambda p: project(p, K)[0], (points,))


def test_bad_shapes_name_the_argument():
    with pytest.raises(ShapeError, match=r"depth must have shape \[B, H, W\].*got \[5, 7\]"):
        depth_to_points(torch.rand(5, 7), torch.eye(3)[None])
    with pytest.raises(ShapeError, match=r"K must have shape \[B, 3, 3\] with B=2"):
        depth_to_points(torch.rand(2, 5, 7), torch.eye(3)[None])
    with pytest.raises(ShapeError, match="points_b"):
        transform_points(torch.eye(4)[None], torch.rand(1, 5, 2))
    with pytest.raises(ShapeError, match="pp"):
        intrinsics_from_focal(torch.tensor([1.0]), 4, 4, pp=torch.zeros(2))
