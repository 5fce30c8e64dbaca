import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from geoadapt.checks import ShapeError
from geoadapt.geometry import (axis_angle_to_matrix, flow_warp, intrinsics_from_focal, inverse_warp, rigid_flow,
                               sample_pixels)


@settings(max_examples=20, deadline=None)
@given(height=st.integers(2, 16), width=st.integers(2, 16), focal=st.floats(5.0, 200.0),
       seed=st.integers(0, 2 ** 16))
def test_identity_pose_is_the_identity_on_valid_pixels(height, width, focal, seed):
    generator = torch.Generator().manual_seed(seed)
    image = torch.rand(2, 3, height, width, generator=generator)
    depth = torch.rand(2, height, width, generator=generator) * 10 + 0.1
    K = intrinsics_from_focal(torch.full((2,), focal), height, width)
    warped, valid = inverse_warp(image, depth, K, torch.eye(4).expand(2, 4, 4))
    assert valid.all()
    assert torch.allclose(warped, image, atol=1e-4)


def test_translation_of_a_fronto_parallel_plane_shifts_by_the_disparity():
    height, width, focal, depth_value = 6, 10, 20.0, 5.0
    image = torch.arange(height * width, dtype=torch.float64).reshape(1, 1, height, width)
    depth = torch.full((1, height, width), depth_value, dtype=torch.float64)
    K = intrinsics_from_focal(torch.tensor([focal], dtype=torch.float64), height, width)
    src_from_dst = torch.eye(4, dtype=torch.float64)[None].clone()
    src_from_dst[0, 0, 3] = 2 * depth_value / focal  # a 2-pixel shift to the right in the source
    warped, valid = inverse_warp(image, depth, K, src_from_dst, padding_mode="zeros")
    assert torch.allclose(warped[..., :-2], image[..., 2:])
    assert valid[..., :-2].all() and not valid[..., -2:].any()


def test_points_behind_the_source_camera_are_invalid():
    depth = torch.ones(1, 4, 4)
    K = intrinsics_from_focal(torch.tensor([4.0]), 4, 4)
    src_from_dst = torch.eye(4)[None].clone()
    src_from_dst[0, 2, 3] = -2.0
    _, valid = inverse_warp(torch.rand(1, 1, 4, 4), depth, K, src_from_dst)
    assert not valid.any()


def test_inverse_warp_is_differentiable_in_image_depth_pose_and_focal():
    image = torch.rand(1, 1, 5, 6, dtype=torch.float64, requires_grad=True)
    depth = (torch.rand(1, 5, 6, dtype=torch.float64) + 1).requires_grad_(True)
    focal = torch.tensor([6.0], dtype=torch.float64, requires_grad=True)
    K = intrinsics_from_focal(focal, 5, 6)
    src_from_dst = torch.eye(4, dtype=torch.float64)[None].clone()
    src_from_dst[0, 0, 3] = 0.13
    src_from_dst.requires_grad_(True)
    warped, _ = inverse_warp(image, depth, K, src_from_dst)
    warped.sum().backward()
    for tensor in (image, depth, focal, src_from_dst):
        assert tensor.grad.abs().sum() > 0


def test_flow_warp_samples_at_pixel_plus_flow():
    image = torch.rand(2, 3, 5, 7)
    flow = torch.zeros(2, 2, 5, 7)
    flow[:, 0] = 1.0
    flow[:, 1] = -1.0
    warped, valid = flow_warp(image, flow)
    assert torch.allclose(warped[:, :, 1:, :-1], image[:, :, :-1, 1:])
    assert valid[:, 1:, :-1].all() and not valid[:, 0].any() and not valid[:, :, -1].any()
    half = torch.full((2, 2, 5, 7), 0.5)
    warped, _ = flow_warp(image, half)
    expected = (image[..., :-1, :-1] + image[..., 1:, :-1] + image[..., :-1, 1:] + image[..., 1:, 1:]) / 4
    assert torch.allclose(warped[..., :-1, :-1], expected, atol=1e-6)


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match="depth_dst"):
        inverse_warp(torch.rand(1, 3, 4, 4), torch.rand(1, 4, 5), torch.eye(3)[None], torch.eye(4)[None])
    with pytest.raises(ShapeError, match=r"flow must have shape \[B, 2, \*, \*\]"):
        flow_warp(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 4))
    with pytest.raises(ValueError, match="padding_mode must be one of"):
        sample_pixels(torch.rand(1, 1, 4, 4), torch.zeros(1, 4, 4, 2), padding_mode="wrap")


def test_rigid_flow_warps_like_the_inverse_warp():
    generator = torch.Generator().manual_seed(3)
    image = torch.rand(2, 3, 12, 14, generator=generator, dtype=torch.float64)
    depth = torch.rand(2, 12, 14, generator=generator, dtype=torch.float64) * 4 + 2
    K = intrinsics_from_focal(torch.tensor([15.0, 22.0], dtype=torch.float64), 12, 14)
    src_from_dst = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    src_from_dst[:, :3, :3] = axis_angle_to_matrix(torch.tensor([[0.02, -0.05, 0.01], [0.0, 0.03, 0.04]],
                                                                dtype=torch.float64))
    src_from_dst[:, :3, 3] = torch.tensor([[0.1, 0.0, 0.2], [-0.1, 0.05, -0.1]], dtype=torch.float64)
    flow, valid = rigid_flow(depth, K, src_from_dst)
    by_flow, inside = flow_warp(image, flow)
    by_depth, expected_valid = inverse_warp(image, depth, K, src_from_dst)
    assert torch.equal(valid, expected_valid) and torch.equal(inside & valid, valid)
    assert 0.3 < valid.double().mean() < 1.0
    assert torch.allclose(by_flow, by_depth, atol=1e-9)


def test_rigid_flow_of_a_plane_translation_is_the_disparity():
    depth = torch.full((1, 6, 10), 5.0)
    K = intrinsics_from_focal(torch.tensor([20.0]), 6, 10)
    src_from_dst = torch.eye(4)[None].clone()
    src_from_dst[0, 0, 3] = 0.5                # disparity 20 * 0.5 / 5 = 2 pixels to the right
    flow, valid = rigid_flow(depth, K, src_from_dst)
    assert torch.allclose(flow[:, 0], torch.full((1, 6, 10), 2.0)) and torch.allclose(flow[:, 1], torch.zeros(1, 6, 10))
    assert valid[..., :-2].all() and not valid[..., -2:].any()
    with pytest.raises(ShapeError, match="src_from_dst"):
        rigid_flow(depth, K, torch.eye(4)[None, :3])
