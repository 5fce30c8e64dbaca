import math

import pytest
import torch

from geoadapt import GeometryOutput
from geoadapt.predict import chain_pair_poses, relative_pose_from_pair, view1_depth
from geoadapt.geometry import (axis_angle_to_matrix, depth_to_points, intrinsics_from_focal,
                               se3_from_rotation_translation, se3_inverse, transform_points)

H, W, FOCAL = 24, 32, 30.0


def _scene(cam1_from_cam0, forward_scale=1.0, reverse_scale=1.0):
    """Point maps of a slanted plane seen by two cameras, as a perfect pair model would predict them."""
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    K = intrinsics_from_focal(torch.tensor([FOCAL], dtype=torch.float64), H, W)
    depth0 = (3.0 + 0.05 * u + 0.03 * v)[None]
    depth1 = (3.2 + 0.04 * u - 0.02 * v)[None]
    x00 = depth_to_points(depth0, K)                                  # view 0's pixels in frame 0
    x11 = depth_to_points(depth1, K)                                  # view 1's pixels in frame 1
    x10 = transform_points(se3_inverse(cam1_from_cam0)[None], x11)    # view 1's pixels in frame 0
    x01 = transform_points(cam1_from_cam0[None], x00)                 # view 0's pixels in frame 1
    conf = torch.ones(1, 2, H, W, dtype=torch.float64)
    forward = GeometryOutput(points=forward_scale * torch.stack([x00, x10], 1), conf=conf)
    reverse = GeometryOutput(points=reverse_scale * torch.stack([x11, x01], 1), conf=conf)
    return forward, reverse


def _pose(angle, axis, translation):
    rotation = axis_angle_to_matrix(torch.tensor(axis, dtype=torch.float64) * angle)
    return se3_from_rotation_translation(rotation, torch.tensor(translation, dtype=torch.float64))


def test_procrustes_recovers_pose_in_forward_scale():
    truth = _pose(math.radians(5), [0.2, 1.0, 0.1], [0.3, -0.1, 0.2])
    forward, reverse = _scene(truth, forward_scale=2.0, reverse_scale=0.5)
    pose, scale = relative_pose_from_pair(forward, reverse, method="procrustes")
    expected = truth.clone()
    expected[:3, 3] *= 2.0
    torch.testing.assert_close(pose[0], expected, atol=1e-8, rtol=0)
    assert float(scale) == pytest.approx(0.25)


def test_pnp_recovers_pose():
    truth = _pose(math.radians(4), [0.0, 1.0, 0.3], [0.2, 0.1, -0.1])
    forward, _ = _scene(truth)
    pose, _ = relative_pose_from_pair(forward, method="pnp")
    torch.testing.assert_close(pose[0], truth, atol=1e-4, rtol=0)


def test_pnp_scores_a_pair_without_a_pose_as_no_motion(caplog):
    # An untrained model's point map can give a zero focal; one such pair must not end the whole evaluation.
    truth = _pose(math.radians(4), [0.0, 1.0, 0.3], [0.2, 0.1, -0.1])
    good, _ = _scene(truth)
    points = torch.cat([good.points, torch.zeros_like(good.points)])  # pair 1: every point at the origin
    with caplog.at_level("WARNING", logger="geoadapt.predict.pair_pose"):
        pose, _ = relative_pose_from_pair(GeometryOutput(points=points, conf=torch.cat([good.conf] * 2)),
                                          method="pnp")
    torch.testing.assert_close(pose[0], truth, atol=1e-4, rtol=0)
    torch.testing.assert_close(pose[1], torch.eye(4, dtype=torch.float64))
    assert "pair 1 of the batch: no PnP pose" in caplog.text


def test_procrustes_needs_reverse_pass():
    forward, _ = _scene(torch.eye(4, dtype=torch.float64))
    with pytest.raises(ValueError, match="needs the reverse pass"):
        relative_pose_from_pair(forward)
    with pytest.raises(ValueError, match="method must be one of"):
        relative_pose_from_pair(forward, method="icp")


def test_chain_links_pair_scales():
    steps = [_pose(0.05 * k, [0, 1, 0], [0.1, 0, 0.2]) for k in range(3)]
    scales = [1.0, 2.0, 0.5]                                     # each pair's own unknown scale
    pair_poses = []
    for step, scale in zip(steps, scales):
        scaled = step.clone()
        scaled[:3, 3] *= scale
        pair_poses.append(scaled)
    depth = torch.rand(6, 5, dtype=torch.float64) + 1
    links = [(float((depth * scales[k]).median()), float((depth * scales[k + 1]).median())) for k in range(2)]
    trajectory = chain_pair_poses(pair_poses, links)
    expected = [torch.eye(4, dtype=torch.float64)]
    for step in steps:
        expected.append(expected[-1] @ se3_inverse(step))
    torch.testing.assert_close(trajectory, torch.stack(expected), atol=1e-10, rtol=0)


def test_view1_depth_agrees_between_passes():
    truth = _pose(math.radians(3), [1.0, 0.2, 0.0], [0.1, 0.2, -0.1])
    forward, reverse = _scene(truth, forward_scale=2.0, reverse_scale=0.5)
    pose, scale = relative_pose_from_pair(forward, reverse)
    from_reverse = view1_depth(forward, pose, reverse, scale)
    from_forward = view1_depth(forward, pose)
    torch.testing.assert_close(from_reverse, from_forward, atol=1e-8, rtol=0)


def test_model_method_reads_the_backbones_own_poses():
    truth = _pose(math.radians(3), [0.1, 1.0, 0.0], [0.1, 0.0, 0.3])
    forward, _ = _scene(truth)
    world_from_cam = torch.stack([torch.eye(4, dtype=torch.float64), se3_inverse(truth)])[None]
    with_poses = GeometryOutput(points=forward.points, conf=forward.conf, world_from_cam=world_from_cam)
    pose, scale = relative_pose_from_pair(with_poses, method="model")
    torch.testing.assert_close(pose[0], truth)
    assert float(scale) == 1.0
    with pytest.raises(ValueError, match="method='model' needs a backbone that predicts poses"):
        relative_pose_from_pair(forward, method="model")


def _matching_scene(shift_px=4, depth=3.0):
    """A fronto-parallel plane and a sideways camera step: view 1's pixel (u, v) sees view 0's (u + shift, v)."""
    torch.manual_seed(0)
    K = intrinsics_from_focal(torch.tensor([FOCAL], dtype=torch.float64), H, W)
    x00 = depth_to_points(torch.full((1, H, W), depth, dtype=torch.float64), K)
    desc0 = torch.nn.functional.normalize(torch.randn(H, W, 16, dtype=torch.float64), dim=-1)
    desc1 = torch.nn.functional.normalize(torch.randn(H, W, 16, dtype=torch.float64), dim=-1)
    desc1[:, :W - shift_px] = desc0[:, shift_px:]
    forward = GeometryOutput(points=torch.stack([x00, x00], 1), conf=torch.ones(1, 2, H, W, dtype=torch.float64),
                             extras={"desc": torch.stack([desc0, desc1])[None]})
    truth = torch.eye(4, dtype=torch.float64)
    truth[0, 3] = -shift_px * depth / FOCAL  # camera 1 sits shift * z / f to the right
    return forward, truth


def test_mutual_nearest_neighbours_keep_only_matches_both_ways():
    from geoadapt.predict.pair_pose import mutual_nearest_neighbours

    a = torch.eye(3)
    b = torch.tensor([[0.0, 1.0, 0.0], [0.9, 0.1, 0.0], [0.8, 0.0, 0.2]])
    i, j = mutual_nearest_neighbours(a, b)
    assert (i.tolist(), j.tolist()) == ([0, 1], [1, 0])  # a[2]'s best is b[2], but b[2]'s best is a[0]


def test_matching_recovers_the_pose_from_descriptor_matches():
    from geoadapt.predict.pair_pose import match_pixels

    forward, truth = _matching_scene()
    pixels0, pixels1 = match_pixels(forward.extras["desc"][0, 0], forward.extras["desc"][0, 1])
    assert len(pixels0) == 12 and torch.equal(pixels1, pixels0 - torch.tensor([4, 0]))
    pose, _ = relative_pose_from_pair(forward, method="matching")
    torch.testing.assert_close(pose[0], truth, atol=1e-6, rtol=0)


def test_matching_without_descriptors_is_an_error_not_a_silent_identity():
    forward, _ = _scene(torch.eye(4, dtype=torch.float64))
    with pytest.raises(ValueError, match="method='matching' needs a backbone with descriptors"):
        relative_pose_from_pair(forward, method="matching")


def test_cli_pose_method_choices_are_the_pose_methods():
    from geoadapt.cli.model_args import POSE_METHOD_CHOICES
    from geoadapt.predict.pair_pose import POSE_METHODS

    assert POSE_METHOD_CHOICES == POSE_METHODS
