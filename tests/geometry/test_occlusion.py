import pytest
import torch

from geoadapt.checks import ShapeError
from geoadapt.geometry import forward_backward_consistency, splatted_mass, visibility_from_splatting


def test_zero_flow_makes_every_pixel_visible():
    flow = torch.zeros(2, 2, 5, 6)
    assert torch.allclose(splatted_mass(flow), torch.ones(2, 5, 6))
    assert visibility_from_splatting(flow).all()


def test_shift_uncovers_the_first_column_of_the_target():
    flow = torch.zeros(1, 2, 4, 6)
    flow[:, 0] = 1.0
    visible = visibility_from_splatting(flow)
    assert not visible[..., 0].any() and visible[..., 1:].all()
    half = torch.zeros(1, 2, 4, 6)
    half[:, 0] = 0.5
    mass = splatted_mass(half)
    assert torch.allclose(mass[..., 0], torch.full((1, 4), 0.5)) and torch.allclose(mass[..., 1:], torch.ones(1, 4, 5))


def test_collision_and_hole():
    flow = torch.zeros(1, 2, 1, 4)
    flow[0, 0, 0, 1] = 1.0  # pixel 1 lands on pixel 2: pixel 1 of t receives nothing, pixel 2 twice
    mass = splatted_mass(flow)
    assert mass[0, 0].tolist() == [1.0, 0.0, 2.0, 1.0]
    assert visibility_from_splatting(flow)[0, 0].tolist() == [True, False, True, True]


def test_forward_backward_consistency():
    forward = torch.zeros(1, 2, 4, 6)
    forward[:, 0] = 1.0
    consistent = forward_backward_consistency(forward, -forward)
    assert consistent[..., :-1].all() and not consistent[..., -1].any()  # the last column leaves the image
    large = torch.zeros(1, 2, 4, 6)
    large[:, 1] = 2.0
    assert not forward_backward_consistency(large, torch.zeros_like(large))[:, :2].any()
    assert forward_backward_consistency(torch.zeros_like(large), torch.zeros_like(large)).all()


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match="flow_fw and flow_bw must have the same shape"):
        forward_backward_consistency(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 5))
    with pytest.raises(ShapeError, match=r"flow must have shape \[B, 2, H, W\]"):
        splatted_mass(torch.zeros(1, 3, 4, 4))
