"""The loss contract, for every entry in LOSSES and OBJECTIVES: on black frames the loss is finite and has a gradient (loss terms
with respect to their prediction, objectives with respect to the parameters of each phase)."""

import pytest
import torch

import geoadapt
from geoadapt.geometry import depth_to_points, intrinsics_from_focal
from geoadapt.registry import LOSSES, OBJECTIVES

B, H, W = 1, 32, 32


def _black():
    return torch.zeros(B, 3, H, W)


def _prediction(*shape, value=1.0):
    return torch.full(shape, value, requires_grad=True)


def _camera():
    return intrinsics_from_focal(torch.full((B,), 0.9 * W), H, W), torch.eye(4).expand(B, 4, 4)


def _point_maps(views=2):
    """``(predicted [B, S, H, W, 3] requiring grad, true points, valid)`` of a fronto-parallel plane."""
    K, _ = _camera()
    truth = depth_to_points(torch.ones(B, H, W), K)[:, None].expand(B, views, H, W, 3).contiguous()
    predicted = (1.5 * truth).requires_grad_()
    return predicted, truth, torch.ones(B, views, H, W, dtype=torch.bool)


def _photometric():
    depth = _prediction(B, H, W)
    K, pose = _camera()
    return (_black(), _black(), depth, K, pose), depth


def _geometry_consistency():
    predicted, _, _ = _point_maps()
    K, pose = _camera()
    flow, visible = torch.zeros(B, 2, H, W), torch.ones(B, H, W)
    return (predicted, predicted.detach().clone(), flow, visible, flow, visible, pose, pose), predicted


def _regression():
    predicted, truth, valid = _point_maps()
    return (predicted, truth, valid), predicted


def _conf_regression():
    predicted, truth, valid = _point_maps()
    return (predicted, torch.full(valid.shape, 2.0), truth, valid), predicted


def _confidence_photometric():
    error = _prediction(B, H, W, value=0.0)
    mask = torch.ones(B, H, W, dtype=torch.bool)
    return (error, torch.full((B, H, W), 2.0), mask, error, mask), error


def _appearance():
    appearance = _prediction(B, 3, H, W, value=0.0)
    return (_black() + appearance, _black(), appearance, _black(), torch.ones(B, H, W)), appearance


def _flow_registration():
    registered = _prediction(B, 3, H, W, value=0.0)
    return (registered, _black(), torch.ones(B, H, W), torch.zeros(B, 2, H, W)), registered


def _depth_smoothness():
    depth = _prediction(B, H, W)
    return (depth, _black()), depth


def _focal_consistency():
    focal = _prediction(B, value=30.0)
    return (focal, torch.full((B,), 28.0)), focal


TERM_INPUTS = {
    "photometric": _photometric,
    "confidence_photometric": _confidence_photometric,
    "geometry_consistency": _geometry_consistency,
    "regr3d": _regression,
    "regr3d_scale_shift_inv": _regression,
    "conf_regr3d_loss": _conf_regression,
    "appearance": _appearance,
    "flow_registration": _flow_registration,
    "depth_smoothness": _depth_smoothness,
    "focal_consistency": _focal_consistency,
}
"""Inputs on black frames for each loss term: ``() -> (tensors, the prediction the gradient must reach)``."""

TINY_NETS = {f"{net}_options": {"encoder": {"encoder": "test_resnet"}}
             for net in ("flow_net", "appearance_net", "pose_net")}
OBJECTIVE_OPTIONS = {"colonadapter": TINY_NETS, "cross_view_completion": {"decoder_dim": 64}}
"""Cheap options (and the tiny backbone's decoder width) per objective; one not named here gets its defaults."""
SNIPPET_OFFSETS = {"colonadapter": (-1, 0, 1)}
"""The frames each objective reads; an objective not named here reads a pair (offsets 0 and 1)."""


TERMS = LOSSES.names()
OBJECTIVE_NAMES = OBJECTIVES.names()


def _black_batch(offsets):
    """A snippet of black frames at ``offsets`` with ground truth (a plane at depth 1, cameras at rest)."""
    K, pose = _camera()
    frames = len(offsets)
    return {"images": torch.zeros(B, frames, 3, H, W), "offsets": torch.tensor([offsets]),
            "depth": torch.ones(B, frames, H, W), "K": K[:, None].expand(B, frames, 3, 3),
            "world_from_cam": pose[:, None].expand(B, frames, 4, 4)}


def test_every_loss_term_has_contract_inputs():
    assert TERMS and set(TERMS) <= set(TERM_INPUTS), f"add inputs for {sorted(set(TERMS) - set(TERM_INPUTS))}"


@pytest.mark.parametrize("name", TERMS)
def test_loss_term_is_finite_on_black_frames_and_has_a_gradient(name):
    tensors, prediction = TERM_INPUTS[name]()
    loss, terms = LOSSES.get(name)()(*tensors)
    assert loss.dim() == 0 and torch.isfinite(loss), name
    assert all(torch.isfinite(value) for value in terms.values()), terms
    loss.backward()
    assert prediction.grad is not None and torch.isfinite(prediction.grad).all()


@pytest.fixture(scope="module")
def backbone():
    torch.manual_seed(0)
    return geoadapt.create_backbone("dust3r_tiny")


def test_every_objective_is_checked():
    assert {"colonadapter", "conf_regr3d"} <= set(OBJECTIVE_NAMES)


@pytest.mark.parametrize("name", OBJECTIVE_NAMES)
def test_objective_is_finite_on_black_frames_and_each_phase_has_a_gradient(name, backbone):
    objective = OBJECTIVES.get(name)(**OBJECTIVE_OPTIONS.get(name, {}))
    groups = objective.parameter_groups(backbone)
    assert set(groups) == set(objective.phases)
    for phase in objective.phases:
        backbone.zero_grad(set_to_none=True)
        objective.zero_grad(set_to_none=True)
        loss, terms = objective(_black_batch(SNIPPET_OFFSETS.get(name, (0, 1))), backbone, phase)
        assert torch.isfinite(loss) and all(torch.isfinite(value) for value in terms.values()), (phase, terms)
        loss.backward()
        reached = [p.grad for p in groups[phase] if p.grad is not None]
        assert reached and all(torch.isfinite(grad).all() for grad in reached), phase
