"""Geometry consistency (eqs. 6-8) on the exact four point maps of a rendered plane pair."""

import pytest
import torch

from geoadapt.geometry import (
    axis_angle_to_matrix,
    se3_from_rotation_translation,
    se3_inverse,
    visibility_from_splatting,
)
from geoadapt.plugins.losses import (
    GeometryConsistencyLoss,
    geometry_consistency_loss,
    shared_scale_normalisation,
    valid_points,
)


def _inputs(pair, point_maps, true_flow):
    forward, reverse = point_maps(pair)
    cam0_from_cam1 = se3_inverse(pair.cam1_from_cam0)
    flow_1_into_0 = true_flow(reverse[:, 0], cam0_from_cam1, pair.K)  # on frame 1's grid, into frame 0
    flow_0_into_1 = true_flow(forward[:, 0], pair.cam1_from_cam0, pair.K)
    visible_1 = visibility_from_splatting(flow_0_into_1)  # frame-1 pixels seen in frame 0
    visible_0 = visibility_from_splatting(flow_1_into_0)
    forward, reverse, factor = shared_scale_normalisation(forward, reverse, valid_points(forward))
    cam1_from_cam0 = pair.cam1_from_cam0.clone()
    cam1_from_cam0[:, :3, 3] /= factor[:, None]  # the pose in the normalised units of the point maps
    return dict(forward_points=forward, reverse_points=reverse, flow_b_into_a=flow_1_into_0, visible_b=visible_1,
                flow_a_into_b=flow_0_into_1, visible_a=visible_0, b_from_a=cam1_from_cam0,
                a_from_b=se3_inverse(cam1_from_cam0))


def _terms(inputs):
    return geometry_consistency_loss(**inputs)[1]


def test_zero_for_consistent_point_maps_and_flows(plane_pair, point_maps, true_flow):
    inputs = _inputs(plane_pair(), point_maps, true_flow)
    assert inputs["visible_a"].float().mean() > 0.7
    terms = _terms(inputs)
    assert float(terms["geometry_pose"]) < 1e-5
    assert float(terms["geometry_flow"]) < 2e-3  # only bilinear resampling error of the curved point field


@pytest.mark.parametrize("factor", [1.1, 1.3])
def test_grows_with_a_scale_error(plane_pair, point_maps, true_flow, factor):
    pair = plane_pair()
    consistent = _terms(_inputs(pair, point_maps, true_flow))
    # A cross-view map at the wrong scale breaks the flow term (within a pass) ...
    inputs = _inputs(pair, point_maps, true_flow)
    inputs["forward_points"] = torch.stack([inputs["forward_points"][:, 0], inputs["forward_points"][:, 1] * factor], 1)
    cross = _terms(inputs)
    assert float(cross["geometry_flow"]) > 100 * float(consistent["geometry_flow"])
    # ... a second pass at another scale than the first breaks the pose term (across passes).
    inputs = _inputs(pair, point_maps, true_flow)
    inputs["reverse_points"] = inputs["reverse_points"] * factor
    scaled = _terms(inputs)
    assert float(scaled["geometry_pose"]) > 1e-2
    inputs["reverse_points"] = inputs["reverse_points"] * factor
    assert float(_terms(inputs)["geometry_pose"]) > float(scaled["geometry_pose"])


def test_pose_term_grows_with_the_pose_error(plane_pair, point_maps, true_flow):
    pair = plane_pair()
    previous = 0.0
    for error in (0.0, 0.02, 0.05, 0.1):
        nudge = se3_from_rotation_translation(axis_angle_to_matrix(torch.tensor([[0.0, error, 0.0]])),
                                              torch.tensor([[error, 0.0, 0.0]]))
        inputs = _inputs(pair, point_maps, true_flow)
        inputs["b_from_a"] = nudge @ inputs["b_from_a"]
        inputs["a_from_b"] = se3_inverse(inputs["b_from_a"])
        pose = float(_terms(inputs)["geometry_pose"])
        assert pose >= previous
        previous = pose
    assert previous > 1e-2


def test_flow_term_trains_only_the_cross_view_points_and_pose_term_reaches_the_pose(plane_pair, point_maps,
                                                                                     true_flow):
    inputs = _inputs(plane_pair(), point_maps, true_flow)
    forward = inputs["forward_points"].clone().requires_grad_()
    reverse = (inputs["reverse_points"] * 1.1).requires_grad_()
    inputs.update(forward_points=forward, reverse_points=reverse)
    loss, _ = geometry_consistency_loss(**inputs, lambda_pose=0.0)
    loss.backward()
    assert float(forward.grad[:, 0].abs().sum()) == 0.0 and float(reverse.grad[:, 0].abs().sum()) == 0.0
    assert float(forward.grad[:, 1].abs().sum()) > 0 and float(reverse.grad[:, 1].abs().sum()) > 0

    pose = inputs["b_from_a"].clone().requires_grad_()
    inputs.update(forward_points=forward.detach(), reverse_points=reverse.detach(), b_from_a=pose,
                  a_from_b=se3_inverse(pose))
    GeometryConsistencyLoss(lambda_flow=0.0)(*inputs.values())[0].backward()
    assert float(pose.grad.abs().sum()) > 0


def test_shared_normalisation_uses_the_forward_factor_only(plane_pair, point_maps):
    forward, reverse = point_maps(plane_pair())
    normalised_forward, normalised_reverse, factor = shared_scale_normalisation(forward, reverse * 3.0,
                                                                                valid_points(forward))
    assert torch.allclose(normalised_forward.norm(dim=-1).mean(), torch.tensor(1.0), atol=1e-5)
    assert torch.allclose(normalised_reverse, reverse * 3.0 / factor.view(-1, 1, 1, 1, 1))


def test_bad_shapes_name_the_argument(plane_pair, point_maps, true_flow):
    inputs = _inputs(plane_pair(), point_maps, true_flow)
    inputs["reverse_points"] = inputs["reverse_points"][:, :, :-1]
    with pytest.raises(ValueError, match="reverse_points"):
        geometry_consistency_loss(**inputs)
