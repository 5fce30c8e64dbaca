import pytest
import torch

from geoadapt.checks import ShapeError
from geoadapt.geometry import (
    axis_angle_to_matrix,
    depth_to_points,
    intrinsics_from_focal,
    pnp_ransac,
    se3_from_rotation_translation,
    se3_inverse,
    transform_points,
)

HEIGHT, WIDTH, FOCAL = 24, 32, 30.0


def _scene():
    depth = torch.rand(1, HEIGHT, WIDTH, dtype=torch.float64) * 3 + 1
    points_cam = depth_to_points(depth, intrinsics_from_focal(torch.tensor([FOCAL], dtype=torch.float64),
                                                              HEIGHT, WIDTH))
    cam_from_world = se3_from_rotation_translation(
        axis_angle_to_matrix(torch.tensor([[0.1, -0.2, 0.05]], dtype=torch.float64)),
        torch.tensor([[0.1, 0.2, -0.3]], dtype=torch.float64))
    points_world = transform_points(se3_inverse(cam_from_world), points_cam)[0]
    return points_world, cam_from_world[0]


def test_recovers_the_camera_pose():
    points, cam_from_world = _scene()
    estimate = pnp_ransac(points, FOCAL)
    assert estimate.dtype == torch.float64 and estimate.shape == (4, 4)
    assert torch.allclose(estimate, cam_from_world, atol=1e-6)


def test_ransac_rejects_outliers_and_mask_is_respected():
    points, cam_from_world = _scene()
    points = points.clone()
    outliers = torch.rand(HEIGHT, WIDTH) < 0.2
    points[outliers] += 2 * torch.randn(int(outliers.sum()), 3, dtype=torch.float64)
    points[0, 0] = float("nan")
    estimate, inliers = pnp_ransac(points, FOCAL, mask=torch.ones(HEIGHT, WIDTH, dtype=torch.bool),
                                   reprojection_error=1.0, return_inliers=True)
    assert torch.allclose(estimate, cam_from_world, atol=1e-6)
    assert inliers.shape == (HEIGHT, WIDTH) and not inliers[0, 0]
    assert inliers[~outliers].float().mean() > 0.95 and inliers[outliers].float().mean() < 0.2


def test_bad_input_is_named():
    points, _ = _scene()
    with pytest.raises(ShapeError, match=r"points must have shape \[H, W, 3\]"):
        pnp_ransac(points[None], FOCAL)
    with pytest.raises(ValueError, match="at least 4"):
        pnp_ransac(points, FOCAL, mask=torch.zeros(HEIGHT, WIDTH, dtype=torch.bool))
    with pytest.raises(ValueError, match="focal must be in"):
        pnp_ransac(points, -1.0)
