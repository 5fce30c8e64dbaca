import math

import pytest
import torch

from geoadapt import GeometryOutput
from geoadapt.eval.pair_pose import chain_pair_poses, relative_pose_from_pair, view1_depth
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
    with caplog.at_level("WARNING", logger="geoadapt.eval.pair_pose"):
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
