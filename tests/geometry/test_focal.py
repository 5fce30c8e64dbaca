import json
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from geoadapt.checks import ShapeError
from geoadapt.geometry import depth_to_points, estimate_focal, focal_of_field_of_view, intrinsics_from_focal

GOLDEN_CASES = ("model", "model_other", "synthetic", "synthetic_clean", "mixed")


@pytest.fixture(scope="module")
def golden(reference_dir):
    from safetensors.torch import load_file

    folder = reference_dir / "dust3r"
    tensors = load_file(str(folder / "golden_postprocess.safetensors"))
    outputs = json.loads((folder / "golden_postprocess.json").read_text())["focal"]["outputs"]
    return tensors, outputs


def _golden_inputs(tensors, case):
    pp = tensors["focal.pp_synthetic" if case.startswith("synthetic") else "focal.pp_model"]
    return tensors[f"focal.pts3d_{case}"], pp


def _assert_close(actual, expected, rtol=1e-5, atol=1e-6):
    expected = torch.tensor(expected, dtype=torch.float64)
    assert torch.all((actual.double() - expected).abs() <= atol + rtol * expected.abs()), (actual, expected)


@pytest.mark.parametrize("case", GOLDEN_CASES)
@pytest.mark.parametrize("mode", ["weiszfeld", "median"])
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_matches_official_dust3r_estimate(golden, case, mode, dtype):
    tensors, outputs = golden
    points, pp = _golden_inputs(tensors, case)
    focal = estimate_focal(points.to(getattr(torch, dtype)), pp.to(getattr(torch, dtype)), mode=mode)
    _assert_close(focal, outputs[f"{case}.{mode}.{dtype}"])


@pytest.mark.parametrize("case", GOLDEN_CASES)
def test_matches_official_clipped_estimate(golden, case):
    tensors, outputs = golden
    points, pp = _golden_inputs(tensors, case)
    focal = estimate_focal(points, pp, min_focal=0.5, max_focal=3.5)
    _assert_close(focal, outputs[f"{case}.weiszfeld_clip_0.5_3.5.float32"])
    _assert_close(focal, tensors[f"focal.out.{case}.weiszfeld_clip_0.5_3.5"].tolist())


def _pinhole_points(focal, height, width, pp=None, dtype=torch.float64):
    depth = torch.rand(len(focal), height, width, dtype=dtype) * 4 + 0.5
    K = intrinsics_from_focal(torch.tensor(focal, dtype=dtype), height, width, pp)
    return depth_to_points(depth, K)


@settings(max_examples=25, deadline=None)
@given(focal=st.floats(10.0, 2000.0), height=st.integers(4, 24), width=st.integers(4, 24),
       mode=st.sampled_from(["weiszfeld", "median"]))
def test_recovers_random_pinhole_focal(focal, height, width, mode):
    points = _pinhole_points([focal], height, width)
    estimate = estimate_focal(points, mode=mode)
    assert estimate.item() == pytest.approx(focal, rel=1e-4)


def test_recovers_focal_with_custom_principal_point_in_float32():
    pp = torch.tensor([[10.0, 7.0], [3.0, 12.0]])
    points = _pinhole_points([60.0, 240.0], 16, 20, pp, dtype=torch.float32)
    assert torch.allclose(estimate_focal(points, pp), torch.tensor([60.0, 240.0]), rtol=1e-4)


def test_weights_remove_corrupted_pixels():
    points = _pinhole_points([80.0], 12, 16)
    points[:, :6] *= torch.tensor([2.0, 1.0, 1.0], dtype=torch.float64)
    weights = torch.ones(1, 12, 16, dtype=torch.float64)
    weights[:, :6] = 0
    assert estimate_focal(points).item() != pytest.approx(80.0, rel=1e-3)
    assert estimate_focal(points, weights=weights).item() == pytest.approx(80.0, rel=1e-6)


def test_gradients_flow_through_the_weiszfeld_estimate():
    points = _pinhole_points([30.0], 5, 6)
    points = points + 0.05 * torch.randn_like(points)
    points.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: estimate_focal(p, iters=3), (points,))
    estimate_focal(points).sum().backward()
    assert points.grad is not None and torch.isfinite(points.grad).all() and points.grad.abs().sum() > 0


def test_clip_uses_the_sixty_degree_focal_base():
    assert focal_of_field_of_view(48, 64) == pytest.approx(64 / (2 * math.tan(math.radians(30))))
    points = _pinhole_points([10.0], 48, 64)
    assert estimate_focal(points, min_focal=0.5).item() == pytest.approx(0.5 * focal_of_field_of_view(48, 64))


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match=r"points must have shape \[B, H, W, 3\]"):
        estimate_focal(torch.rand(4, 5, 3))
    with pytest.raises(ShapeError, match="pp"):
        estimate_focal(torch.rand(2, 4, 5, 3), pp=torch.zeros(1, 2))
    with pytest.raises(ValueError, match="mode must be one of"):
        estimate_focal(torch.rand(1, 4, 5, 3), mode="mean")
    with pytest.raises(ValueError, match="weights are only supported"):
        estimate_focal(torch.rand(1, 4, 5, 3), mode="median", weights=torch.ones(1, 4, 5))


def test_half_precision_points_are_estimated_in_float32():
    points = _pinhole_points([70.0], 16, 20, dtype=torch.float32).to(torch.bfloat16)
    estimate = estimate_focal(points)
    assert estimate.dtype == torch.float32
    assert estimate.item() == pytest.approx(70.0, rel=2e-2)
