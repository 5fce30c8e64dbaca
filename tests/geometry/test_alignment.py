import numpy as np
import pytest
import torch
from evo.core.geometry import umeyama_alignment
from hypothesis import given, settings
from hypothesis import strategies as st

from geoadapt.checks import ShapeError
from geoadapt.geometry import (
    axis_angle_to_matrix,
    procrustes,
    relative_pose_from_points,
    se3_from_rotation_translation,
    transform_points,
    umeyama,
)

vectors = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)


def _rotation(axis_angle):
    return axis_angle_to_matrix(torch.tensor(axis_angle, dtype=torch.float64))


@settings(max_examples=30, deadline=None)
@given(axis_angle=vectors, translation=vectors, log_scale=st.floats(-3.0, 3.0), seed=st.integers(0, 2 ** 16))
def test_umeyama_recovers_a_random_similarity(axis_angle, translation, log_scale, seed):
    src = torch.randn(1, 12, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
    rotation, translation = _rotation(axis_angle), torch.tensor(translation, dtype=torch.float64)
    scale = float(np.exp(log_scale))
    dst = scale * src @ rotation.T + translation
    s, R, t = umeyama(src, dst)
    assert s.item() == pytest.approx(scale, rel=1e-6)
    assert torch.allclose(R[0], rotation, atol=1e-6)
    assert torch.allclose(t[0], translation, atol=1e-6 * max(1.0, scale))


@settings(max_examples=30, deadline=None)
@given(axis_angle=vectors, translation=vectors, seed=st.integers(0, 2 ** 16))
def test_procrustes_recovers_a_random_rigid_motion(axis_angle, translation, seed):
    src = torch.randn(2, 9, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
    rotation, translation = _rotation(axis_angle), torch.tensor(translation, dtype=torch.float64)
    dst = src @ rotation.T + translation
    R, t = procrustes(src, dst)
    assert torch.allclose(R, rotation.expand(2, 3, 3), atol=1e-6)
    assert torch.allclose(t, translation.expand(2, 3), atol=1e-6)


def test_umeyama_matches_evo_on_noisy_points():
    src = torch.randn(3, 30, 3, dtype=torch.float64)
    dst = 1.7 * src @ _rotation([0.4, -0.2, 1.0]).T + 0.3 + 0.2 * torch.randn_like(src)
    s, R, t = umeyama(src, dst)
    for item in range(3):
        R_evo, t_evo, s_evo = umeyama_alignment(src[item].numpy().T, dst[item].numpy().T, True)
        assert s[item].item() == pytest.approx(s_evo, rel=1e-10)
        assert np.allclose(R[item].numpy(), R_evo, atol=1e-10) and np.allclose(t[item].numpy(), t_evo, atol=1e-10)


def test_zero_weights_ignore_outliers_and_rotation_stays_proper():
    src = torch.randn(1, 20, 3, dtype=torch.float64)
    dst = src @ _rotation([0.1, 0.2, 0.3]).T
    dst[:, :5] = torch.randn(1, 5, 3, dtype=torch.float64) * 10
    weights = torch.ones(1, 20, dtype=torch.float64)
    weights[:, :5] = 0
    R, t = procrustes(src, dst, weights)
    assert torch.allclose(R[0], _rotation([0.1, 0.2, 0.3]), atol=1e-10)
    mirrored = src * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    _, R, _ = umeyama(src, mirrored)
    assert torch.det(R).item() == pytest.approx(1.0)


def test_relative_pose_from_points_with_scale_and_invalid_points():
    points_a = torch.rand(2, 4, 5, 3, dtype=torch.float64) + 1
    b_from_a = se3_from_rotation_translation(_rotation([[0.2, 0.1, -0.3], [0.0, 0.5, 0.1]]),
                                             torch.tensor([[0.1, 0.2, 0.3], [1.0, 0.0, -1.0]], dtype=torch.float64))
    points_b = transform_points(b_from_a, points_a)
    points_a[0, 0, 0] = float("nan")
    estimate = relative_pose_from_points(points_a, points_b)
    assert torch.allclose(estimate, b_from_a, atol=1e-10)
    scaled = relative_pose_from_points(points_a, 2 * points_b, with_scale=True)
    assert torch.allclose(scaled[:, :3], 2 * b_from_a[:, :3], atol=1e-10)


def test_umeyama_is_differentiable():
    src = torch.randn(1, 8, 3, dtype=torch.float64)
    dst = (src @ _rotation([0.3, 0.1, 0.2]).T + 0.05 * torch.randn_like(src)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda d: umeyama(src, d)[1], (dst,))


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match=r"dst must have shape \[B, N, 3\] with N=5"):
        umeyama(torch.rand(1, 5, 3), torch.rand(1, 6, 3))
    with pytest.raises(ValueError, match="weights must have a positive sum"):
        umeyama(torch.rand(1, 5, 3), torch.rand(1, 5, 3), torch.zeros(1, 5))
    with pytest.raises(ShapeError, match="points_b"):
        relative_pose_from_points(torch.rand(1, 4, 4, 3), torch.rand(1, 4, 3, 3))
