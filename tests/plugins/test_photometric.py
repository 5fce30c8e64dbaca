"""Photometric losses on a rendered Lambertian plane with known depth, pose and K."""

import pytest
import torch

from geoadapt.geometry import axis_angle_to_matrix, se3_from_rotation_translation
from geoadapt.plugins.losses import (
    ConfidencePhotometricLoss,
    PhotometricLoss,
    confidence_photometric_loss,
    confidence_weighted_loss,
    photometric_error,
    photometric_loss,
)
from geoadapt.geometry import se3_inverse


def _loss(pair, depth, cam1_from_cam0):
    # Reconstruct frame 0 from frame 1: the source is frame 1, source_from_target = cam1_from_cam0.
    return photometric_loss(pair.image0, pair.image1, depth, pair.K, cam1_from_cam0)[0]


def test_true_geometry_gives_far_lower_loss_than_perturbed(plane_pair):
    pair = plane_pair()
    true = _loss(pair, pair.depth0, pair.cam1_from_cam0)
    deeper = _loss(pair, pair.depth0 * 1.3, pair.cam1_from_cam0)
    nudge = se3_from_rotation_translation(axis_angle_to_matrix(torch.tensor([[0.0, 0.03, 0.0]])),
                                          torch.tensor([[0.03, 0.0, 0.0]]))
    wrong_pose = _loss(pair, pair.depth0, nudge @ pair.cam1_from_cam0)
    identity = photometric_loss(pair.image0, pair.image0, pair.depth0, pair.K, torch.eye(4)[None])[0]
    assert float(identity) < 1e-6
    assert float(true) < 0.2 * float(deeper)
    assert float(true) < 0.2 * float(wrong_pose)


def test_gradient_with_respect_to_depth_points_towards_the_truth(plane_pair):
    pair = plane_pair()
    for factor in (1.15, 0.87):
        depth = (pair.depth0 * factor).requires_grad_()
        _loss(pair, depth, pair.cam1_from_cam0).backward()
        error = (depth - pair.depth0).detach()
        # A descent step -grad must move depth towards the truth on most pixels that see a gradient.
        seen = depth.grad.abs() > 0
        agree = (depth.grad * error > 0) & seen
        assert seen.sum() > 1000
        assert agree.sum() > 0.7 * seen.sum()
        step = depth.detach() - 0.05 * depth.grad.sign()
        assert float(_loss(pair, step, pair.cam1_from_cam0)) < float(_loss(pair, depth.detach(), pair.cam1_from_cam0))


def test_photometric_error_is_zero_for_equal_images_and_bounded():
    image = torch.rand(2, 3, 16, 16)
    assert float(photometric_error(image, image).abs().max()) < 1e-6
    error = photometric_error(image, 1 - image)
    assert error.shape == (2, 16, 16) and float(error.max()) <= 1.0 and float(error.min()) >= 0.0


def test_confidence_weighted_loss_can_be_negative_and_rewards_confidence_where_error_is_small():
    error = torch.full((1, 8, 8), 0.01)
    confidence = torch.full((1, 8, 8), 5.0, requires_grad=True)
    loss, terms = confidence_weighted_loss(error, confidence, beta=0.2)
    assert float(loss) < 0  # documented: C >= 1 and -beta log C wins where the error is small
    loss.backward()
    assert bool((confidence.grad < 0).all())  # larger C lowers the loss where error < beta / C
    assert set(terms) == {"confidence_weighted", "log_confidence"}


@pytest.mark.parametrize("confidence_value", [0.0, -1.0, float("inf")])
def test_confidence_guards_give_finite_values(confidence_value):
    error = torch.rand(1, 8, 8)
    confidence = torch.full((1, 8, 8), confidence_value)
    mask = torch.ones(1, 8, 8, dtype=torch.bool) if confidence_value != float("inf") else torch.zeros(1, 8, 8, dtype=torch.bool)
    loss, _ = confidence_weighted_loss(error, confidence, mask)
    assert torch.isfinite(loss)


def test_empty_mask_gives_zero_not_nan():
    error = torch.rand(1, 8, 8, requires_grad=True)
    loss, _ = confidence_photometric_loss(error, torch.ones(1, 8, 8), torch.zeros(1, 8, 8, dtype=torch.bool),
                                          error, torch.zeros(1, 8, 8, dtype=torch.bool))
    assert float(loss) == 0.0
    loss.backward()
    assert torch.isfinite(error.grad).all()


def test_eq5_mixes_the_two_frames_with_their_weights():
    error_t, error_other = torch.full((1, 4, 4), 0.3), torch.full((1, 4, 4), 0.5)
    confidence = torch.full((1, 4, 4), 2.0)
    loss, terms = confidence_photometric_loss(error_t, confidence, None, error_other, None,
                                              beta=0.2, lambda_conf=0.9, lambda_photo=0.1)
    expected = 0.9 * (2.0 * 0.3 - 0.2 * torch.log(torch.tensor(2.0))) + 0.1 * 0.5
    assert torch.allclose(loss, expected)
    assert torch.allclose(terms["photometric_other"], torch.tensor(0.5))


def test_module_twins_match_functions_and_reject_unknown_options(plane_pair):
    pair = plane_pair()
    module = PhotometricLoss(alpha=0.5)
    expected = photometric_loss(pair.image0, pair.image1, pair.depth0, pair.K, pair.cam1_from_cam0, alpha=0.5)[0]
    assert torch.allclose(module(pair.image0, pair.image1, pair.depth0, pair.K, pair.cam1_from_cam0)[0], expected)
    with pytest.raises(TypeError, match="unknown option.*lambda_cof"):
        ConfidencePhotometricLoss(lambda_cof=0.9)


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="target"):
        photometric_error(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 9))
    with pytest.raises(ValueError, match="alpha"):
        photometric_error(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8), alpha=1.5)
