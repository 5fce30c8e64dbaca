"""Smoothness, Laplacian-pyramid, appearance and focal-consistency terms."""

import pytest
import torch

from geoadapt.plugins.losses import (
    AppearanceLoss,
    DepthSmoothnessLoss,
    FocalConsistencyLoss,
    appearance_loss,
    depth_smoothness_loss,
    edge_aware_smoothness,
    flow_registration_loss,
    focal_consistency_loss,
    laplacian_pyramid_l1,
)


def test_edge_aware_smoothness_is_zero_for_a_constant_field_and_lower_along_image_edges():
    image = torch.zeros(1, 3, 16, 16)
    image[..., 8:] = 1.0  # a vertical edge between columns 7 and 8
    assert float(edge_aware_smoothness(torch.full((1, 2, 16, 16), 3.0), image)) == 0.0
    step_at_edge = torch.zeros(1, 1, 16, 16)
    step_at_edge[..., 8:] = 1.0
    step_elsewhere = torch.zeros(1, 1, 16, 16)
    step_elsewhere[..., 4:] = 1.0
    assert float(edge_aware_smoothness(step_at_edge, image)) < float(edge_aware_smoothness(step_elsewhere, image))


def test_depth_smoothness_is_scale_invariant_and_weighted_by_scale():
    depth = torch.rand(2, 32, 32) + 1.0
    image = torch.rand(2, 3, 32, 32)
    loss, terms = depth_smoothness_loss(depth, image)
    assert torch.allclose(loss, depth_smoothness_loss(depth * 7.0, image)[0], rtol=1e-4)
    coarse, _ = depth_smoothness_loss(depth, image, scale=2)
    assert float(coarse) < float(loss)  # divided by 2^2
    assert torch.allclose(DepthSmoothnessLoss(scale=2)(depth, image)[0], coarse)
    assert set(terms) == {"depth_smoothness"}


def test_laplacian_l1_is_zero_for_equal_images_and_ignores_masked_pixels():
    image = torch.rand(1, 3, 32, 48)
    mask = torch.ones(1, 32, 48)
    assert float(laplacian_pyramid_l1(image, image, mask)) < 1e-7
    other = image.clone()
    other[..., :, :24] = torch.rand(1, 3, 32, 24)
    assert float(laplacian_pyramid_l1(other, image, mask)) > 1e-2
    mask[..., :24] = 0
    assert float(laplacian_pyramid_l1(other, image, mask)) < 1e-7


def test_flow_registration_loss_adds_weighted_smoothness():
    image = torch.rand(1, 3, 16, 16)
    flow = torch.randn(1, 2, 16, 16)
    mask = torch.ones(1, 16, 16)
    loss, terms = flow_registration_loss(image, image, mask, flow, scale=1, flow_smoothness=1e-3)
    assert torch.allclose(loss, terms["flow_registration"] + 1e-3 * terms["flow_smoothness"])
    assert float(terms["flow_smoothness"]) > 0


def test_appearance_terms_vanish_for_a_perfect_constant_calibration():
    target = torch.rand(1, 3, 16, 16) * 0.5
    change = torch.full_like(target, 0.1)
    visible = torch.ones(1, 16, 16)
    calibrated = (target + change).clamp(0, 1)
    loss, terms = appearance_loss(calibrated, calibrated, change, target, visible)
    assert float(loss) < 1e-7 and set(terms) == {"appearance_constraint", "appearance_smoothness"}
    noisy = change + 0.1 * torch.randn_like(change)
    assert float(AppearanceLoss()(calibrated, calibrated + 0.05, noisy, target, visible)[0]) > 1e-4


def test_focal_consistency_is_relative_symmetric_and_batch_size_free():
    a, b = torch.tensor([100.0, 200.0]), torch.tensor([110.0, 200.0])
    loss, _ = focal_consistency_loss(a, b)
    assert torch.allclose(loss, torch.tensor((10 / 210) / 2))
    assert torch.allclose(loss, focal_consistency_loss(b, a)[0])
    assert torch.allclose(focal_consistency_loss(a * 3, b * 3)[0], loss)
    assert torch.allclose(FocalConsistencyLoss()(a.repeat(4), b.repeat(4))[0], loss)
    with pytest.raises(ValueError, match="focal_b"):
        focal_consistency_loss(a, b[:1])
