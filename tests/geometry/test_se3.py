import cv2
import numpy as np
import pytest
import torch

from geoadapt.checks import ShapeError
from geoadapt.geometry import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    rotation_angle,
    se3_from_rotation_translation,
    se3_inverse,
)


def test_axis_angle_round_trip_any_batch_shape():
    axis_angle = torch.randn(3, 4, 3, dtype=torch.float64)
    axis_angle = axis_angle / axis_angle.norm(dim=-1, keepdim=True) * torch.rand(3, 4, 1, dtype=torch.float64) * 3
    rotation = axis_angle_to_matrix(axis_angle)
    assert rotation.shape == (3, 4, 3, 3)
    assert torch.allclose(rotation @ rotation.transpose(-1, -2), torch.eye(3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(matrix_to_axis_angle(rotation), axis_angle, atol=1e-9)
    assert torch.allclose(rotation_angle(rotation), axis_angle.norm(dim=-1), atol=1e-9)


def test_axis_angle_matches_opencv_rodrigues():
    axis_angle = np.array([0.3, -1.2, 0.7])
    expected = cv2.Rodrigues(axis_angle)[0]
    assert np.allclose(axis_angle_to_matrix(torch.from_numpy(axis_angle)).numpy(), expected, atol=1e-12)


def test_se3_inverse_and_composition():
    rotation = axis_angle_to_matrix(torch.randn(2, 5, 3, dtype=torch.float64))
    translation = torch.randn(2, 5, 3, dtype=torch.float64)
    a_from_b = se3_from_rotation_translation(rotation, translation)
    assert a_from_b.shape == (2, 5, 4, 4)
    assert torch.allclose(a_from_b[..., :3, 3], translation)
    b_from_a = se3_inverse(a_from_b)
    assert torch.allclose(b_from_a @ a_from_b, torch.eye(4, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(b_from_a, torch.linalg.inv(a_from_b), atol=1e-12)


def test_bad_shapes_name_the_argument():
    with pytest.raises(ShapeError, match=r"aa \(axis-angle\)"):
        axis_angle_to_matrix(torch.zeros(4, 2))
    with pytest.raises(ShapeError, match="share leading dims"):
        se3_from_rotation_translation(torch.eye(3).expand(2, 3, 3), torch.zeros(3, 3))
    with pytest.raises(ShapeError, match=r"T \(transform\) must have shape \[\.\.\., 4, 4\]"):
        se3_inverse(torch.eye(3))
