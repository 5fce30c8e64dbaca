"""Direct photometric pose alignment (plugins/affiliation/pose_alignment.py)."""

import pytest
import torch

from geoadapt.geometry import intrinsics_from_focal, project, rotation_angle, se3_inverse
from geoadapt.plugins.affiliation.pose_alignment import align_pose_photometric, resize_intrinsics
from geoadapt.plugins.losses import photometric_loss


def test_resized_intrinsics_follow_corner_aligned_resampling():
    K = intrinsics_from_focal(torch.tensor([50.0]), 64, 96)
    points = torch.tensor([[[[0.3, -0.2, 2.0], [-0.5, 0.4, 3.0]]]])
    uv, _ = project(points, K)
    resized_uv, _ = project(points, resize_intrinsics(K, (64, 96), (32, 48)))
    expected = uv * torch.tensor([47 / 95, 31 / 63])
    assert torch.allclose(resized_uv, expected, atol=1e-5)


def _pose_error(a_from_b, truth):
    difference = a_from_b @ se3_inverse(truth)
    return float(rotation_angle(difference[:, :3, :3]).max()), float(difference[:, :3, 3].norm(dim=-1).max())


def test_alignment_recovers_the_motion_of_a_plane_from_the_identity(plane_pair):
    pair = plane_pair(64, 64, batch=2, motion=(0.03, -0.04, 0.02, 0.15, 0.08, 0.05))
    identity = torch.eye(4).repeat(2, 1, 1)
    refined = align_pose_photometric(pair.image0, pair.image1, pair.depth0, pair.K, identity,
                                     steps=(60, 40)).source_from_target
    start_rotation, start_translation = _pose_error(identity, pair.cam1_from_cam0)
    rotation, translation = _pose_error(refined, pair.cam1_from_cam0)
    assert rotation < 0.2 * start_rotation and translation < 0.2 * start_translation
    errors = [float(photometric_loss(pair.image0, pair.image1, pair.depth0, pair.K, pose)[0])
              for pose in (identity, refined)]
    assert errors[1] < 0.3 * errors[0]
    assert not refined.requires_grad


def test_the_focal_fitted_with_the_pose_moves_towards_the_true_one_and_is_shared_by_a_group(plane_pair):
    pair = plane_pair(64, 64, batch=2, motion=(0.03, -0.04, 0.02, 0.15, 0.08, 0.05))
    wrong_K = pair.K.clone()
    wrong_K[:, 0, 0] *= 1.3
    wrong_K[:, 1, 1] *= 1.3
    identity = torch.eye(4).repeat(2, 1, 1)
    pose, K = align_pose_photometric(pair.image0, pair.image1, pair.depth0, wrong_K, identity, steps=(80, 60),
                                     focal_groups=torch.tensor([0, 0]))
    ratio = K[:, 0, 0] / pair.K[:, 0, 0]
    assert float(ratio.log().abs().max()) < 0.25 * float(torch.tensor(1.3).log())
    assert torch.allclose(K[0], K[1]) and torch.allclose(K[:, 0, 0], K[:, 1, 1])
    assert torch.equal(K[:, :2, 2], wrong_K[:, :2, 2])  # the principal point is kept
    fixed = align_pose_photometric(pair.image0, pair.image1, pair.depth0, wrong_K, identity, steps=(2,))
    assert torch.equal(fixed.K, wrong_K)


def test_zero_steps_return_the_initial_pose_and_the_inputs_get_no_gradient(plane_pair):
    pair = plane_pair(32, 32)
    initial = pair.cam1_from_cam0.clone().requires_grad_(True)
    depth = pair.depth0.clone().requires_grad_(True)
    refined, K = align_pose_photometric(pair.image0, pair.image1, depth, pair.K, initial, steps=(0,),
                                        focal_groups=torch.tensor([0]))
    assert torch.allclose(refined, pair.cam1_from_cam0, atol=1e-6) and torch.allclose(K, pair.K)
    align_pose_photometric(pair.image0, pair.image1, depth, pair.K, initial, steps=(2,))
    assert initial.grad is None and depth.grad is None


def test_bad_arguments_are_named(plane_pair):
    pair = plane_pair(32, 32)
    initial = torch.eye(4)[None]
    with pytest.raises(ValueError, match="steps"):
        align_pose_photometric(pair.image0, pair.image1, pair.depth0, pair.K, initial, steps=())
    with pytest.raises(ValueError, match="depth"):
        align_pose_photometric(pair.image0, pair.image1, pair.depth0[:, :16], pair.K, initial)
    with pytest.raises(ValueError, match="focal_groups"):
        align_pose_photometric(pair.image0, pair.image1, pair.depth0, pair.K, initial, focal_groups=torch.tensor([-1]))
    with pytest.raises(ValueError, match="lr"):
        align_pose_photometric(pair.image0, pair.image1, pair.depth0, pair.K, initial, lr=0.0)
